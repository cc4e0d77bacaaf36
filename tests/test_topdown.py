"""Top-down maps extruded into scenes: exact box cover, the castle's free area, bad maps."""

from __future__ import annotations

import numpy as np
import pytest

from falcon.sim.navigation.navgrid import build_navgrid
from falcon.sim.scenes.loading import load_scene
from falcon.sim.scenes.topdown import blocked_rectangles, load_topdown, scene_from_topdown
from falcon.errors import FalconInputError

CASTLE = "skokloster-castle_topdown_islands.npy"


def test_blocked_rectangles_cover_the_cells_exactly():
    rng = np.random.default_rng(0)
    blocked = rng.random((40, 30)) < 0.4
    blocked[5:20, 3:12] = True  # a big block that rows must merge
    rects = blocked_rectangles(blocked)
    cover = np.zeros(blocked.shape, dtype=np.int64)
    for iy0, ix0, iy1, ix1 in rects:
        cover[iy0:iy1, ix0:ix1] += 1
    np.testing.assert_array_equal(cover, blocked.astype(np.int64))  # exact, no overlap
    assert len(rects) < blocked.sum() / 2  # runs and merged rows, not one box per cell


def test_small_map_round_trips_through_the_navgrid():
    nav = np.full((30, 50), -1, dtype=np.int32)
    nav[2:28, 2:20] = 0  # room A
    nav[2:28, 30:48] = 0  # room B
    nav[12:18, 20:30] = 0  # corridor joining them
    scene = scene_from_topdown(nav, cell=0.1, wall_height=2.5, name="two_rooms")
    assert scene.mesh.bounds[1, 2] == pytest.approx(2.5) and scene.mesh.bounds[0, 2] == pytest.approx(-0.1)
    grid = build_navgrid(scene, cell=0.1, robot_radius=0.0)
    # The grid has a one-cell margin around the map: the interior is the map itself.
    np.testing.assert_array_equal(grid.free[1:31, 1:51], nav >= 0)
    assert grid.num_islands == 1
    fine = build_navgrid(scene, cell=0.05, robot_radius=0.25)
    assert fine.free_area_m2 == pytest.approx(scene.meta["map_navigable_area_m2"], rel=1e-6)
    assert fine.num_islands == 1  # the 0.6 m corridor admits a 0.25 m robot


def test_castle_map_free_area_matches(shared_scenes):
    scene = load_topdown(shared_scenes / CASTLE)
    assert scene.meta["map_navigable_area_m2"] == pytest.approx(224.97)
    assert len(scene.mesh.faces) < 5000  # merged boxes, not a box per cell
    assert scene.mesh.bounds[1, 2] == pytest.approx(2.5)
    grid = build_navgrid(scene)  # 0.05 m cells
    assert grid.free_area_m2 == pytest.approx(224.97, rel=0.05)
    assert 0 < grid.navigable_area_m2 < grid.free_area_m2
    assert grid.island_areas[grid.largest_island()] > 150.0
    # load_scene dispatches .npy maps to the same extrusion.
    assert len(load_scene(shared_scenes / CASTLE).mesh.faces) == len(scene.mesh.faces)


def test_bool_maps_are_accepted():
    nav = np.zeros((20, 20), dtype=bool)
    nav[3:17, 3:17] = True
    grid = build_navgrid(scene_from_topdown(nav, cell=0.1), cell=0.1, robot_radius=0.0)
    assert grid.free_area_m2 == pytest.approx(14 * 14 * 0.01)


@pytest.mark.parametrize(
    ("array", "message"),
    [
        (np.zeros((10, 10), dtype=np.float32), "integer .* or bool dtype, got float32"),
        (np.zeros((4, 4, 4), dtype=np.int32), "2-D array"),
        (np.full((5, 5), -2, dtype=np.int64), "values must be -1"),
        (np.full((5, 5), -1, dtype=np.int8), "no navigable cell"),
        (np.array(["a", "b"]), "dtype"),
    ],
)
def test_bad_maps_are_rejected(tmp_path, array, message):
    path = tmp_path / "map.npy"
    np.save(path, array)
    with pytest.raises(FalconInputError, match=message) as info:
        load_topdown(path)
    assert "map.npy" in str(info.value)


def test_unreadable_npy(tmp_path):
    path = tmp_path / "broken.npy"
    path.write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(FalconInputError, match="broken.npy: cannot read the top-down map"):
        load_topdown(path)
    obj = tmp_path / "objects.npy"
    np.save(obj, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(FalconInputError, match="objects.npy"):
        load_topdown(obj)

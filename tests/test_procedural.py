"""Procedural scenes: determinism, sizes, doors, furniture heights, y-up export, one navigable island."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from falcon.sim.navigation.navgrid import build_navgrid
from falcon.sim.scenes.procedural import FAMILIES, export_scene, generate_layout, generate_scene, scene_glb_bytes
from falcon.sim.scenes.loading import load_scene
from falcon.errors import FalconInputError

SEEDS = range(4)


@pytest.mark.parametrize("family", FAMILIES)
def test_same_seed_same_bytes(family):
    a = scene_glb_bytes(generate_scene(family, 11))
    assert a == scene_glb_bytes(generate_scene(family, 11))
    assert a != scene_glb_bytes(generate_scene(family, 12))


@pytest.mark.parametrize("family", FAMILIES)
def test_one_navigable_island_for_the_robot(family):
    for seed in SEEDS:
        scene = generate_scene(family, seed)
        grid = build_navgrid(scene.mesh, cell=0.05, robot_radius=0.25)
        assert grid.num_islands == 1, (family, seed, grid.island_areas)
        # Most of the floor is usable: furniture and walls do not eat the scene.
        assert grid.navigable_area_m2 > 0.4 * scene.meta["area_m2"], (family, seed)


def test_family_sizes_and_room_counts():
    for seed in SEEDS:
        home = generate_layout("home", seed).plan
        assert 40.0 <= home.area_m2 <= 200.0 and 3 <= len(home.rooms) <= 8
        office = generate_layout("office", seed).plan
        assert 100.0 <= office.area_m2 <= 500.0
        assert len(office.corridors) >= 1 and len(office.rooms) >= 4
        hall = generate_layout("hall", seed)
        assert hall.plan.area_m2 >= 150.0 and len(hall.plan.rooms) <= 3
        assert min((r[2] - r[0]) * (r[3] - r[1]) for r in hall.plan.rooms) >= 40.0  # large open rooms
    assert sum(len(generate_layout("hall", s).columns) for s in SEEDS) > 0


@pytest.mark.parametrize("family", FAMILIES)
def test_doors_walls_and_furniture(family):
    heights = []
    for seed in SEEDS:
        layout = generate_layout(family, seed)
        assert 2.5 <= layout.wall_height <= 3.0
        doors = [d1 - d0 for w in layout.plan.walls for d0, d1 in w.doors]
        assert len(layout.plan.rooms) == 1 or doors
        assert all(width >= 0.9 for width in doors)
        heights += [h for _, h in layout.items]
    heights = np.asarray(heights)
    assert (heights < 0.5).any() and (heights > 1.0).any()  # low boxes only seen looking down
    assert len(np.unique(np.round(heights, 2))) > 5


def test_mesh_is_boxes_in_the_project_frame():
    scene = generate_scene("home", 3)
    layout = generate_layout("home", 3)
    mesh = scene.mesh
    assert len(mesh.faces) % 12 == 0 and len(mesh.faces) < 2000  # cheap for the ray-cast camera
    assert mesh.bounds[0, 2] == pytest.approx(-0.1) and mesh.bounds[1, 2] == pytest.approx(layout.wall_height + 0.1)
    grid = build_navgrid(mesh)
    assert grid.floor_z == pytest.approx(0.0, abs=1e-6)


def test_export_writes_y_up_glb_and_metadata(tmp_path):
    scene = generate_scene("office", 2)
    glb = export_scene(scene, tmp_path)
    assert glb == tmp_path / "office_00002.glb"
    assert glb.read_bytes() == scene_glb_bytes(scene)
    meta = json.loads((tmp_path / "office_00002.json").read_text())
    assert meta["family"] == "office" and meta["seed"] == 2 and meta["area_m2"] == pytest.approx(scene.meta["area_m2"])
    raw = trimesh.load(glb, force="mesh")  # glTF convention: y is up in the file
    assert raw.extents[1] == pytest.approx(meta["wall_height_m"] + 0.2, abs=1e-4)
    loaded = load_scene(glb)
    assert loaded.meta["family"] == "office" and loaded.meta["up_source"] == "stage_config"
    np.testing.assert_allclose(loaded.mesh.bounds, scene.mesh.bounds, atol=1e-5)
    assert not list(tmp_path.glob(".*"))  # no temp files left behind


def test_bad_family_or_seed():
    with pytest.raises(FalconInputError, match="accepted: home, office, hall"):
        generate_scene("castle", 0)
    with pytest.raises(FalconInputError, match="seed"):
        generate_scene("home", -1)


def test_furniture_that_walls_off_a_pocket_is_removed():
    from falcon.sim.scenes.layout import bsp_plan
    from falcon.sim.scenes.procedural import Layout, _assemble, _ensure_connected

    plan = bsp_plan(np.random.default_rng(0), 8.0, 6.0, 1, min_side=2.6, door_width=1.0, thickness=0.12)
    ring = [((2.0, 2.0, 4.0, 2.3), 0.8), ((2.0, 3.7, 4.0, 4.0), 0.8), ((2.0, 2.3, 2.3, 3.7), 0.8), ((3.7, 2.3, 4.0, 3.7), 0.8)]
    sofa = ((6.0, 0.06, 7.5, 0.9), 0.8)
    layout = Layout(plan, [], ring + [sofa], 2.7)
    before = build_navgrid(_assemble("ring", layout, {}).mesh)
    assert before.num_islands == 2  # the ring's inside is cut off
    fixed = _ensure_connected(_assemble("ring", layout, {}), layout, {})
    assert build_navgrid(fixed.mesh).num_islands == 1
    assert fixed.meta["furniture"] == 1  # only the ring went; the sofa stays

"""NavGrid: erosion, islands, geodesic fields against analytic geometry, paths, sampling, mesh occupancy."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from falcon.sim.navigation.navgrid import NavGrid, build_navgrid
from falcon.errors import FalconInputError

CELL = 0.05


def room(width_m: float, height_m: float, cell: float = CELL) -> np.ndarray:
    """Free mask of an empty rectangular room (the grid border is its wall)."""
    return np.ones((round(height_m / cell), round(width_m / cell)), dtype=bool)


def cell_centres(grid: NavGrid) -> np.ndarray:
    ny, nx = grid.shape
    iy, ix = np.meshgrid(np.arange(ny), np.arange(nx), indexing="ij")
    return grid.cell_to_world(np.stack([iy, ix], axis=-1))


def test_cell_world_round_trip_and_convention():
    grid = NavGrid.from_free_mask(room(2.0, 1.0), origin=(-1.0, 3.0), cell=CELL, robot_radius=0.0)
    assert grid.shape == (20, 40)
    # Cell (iy, ix) centre = origin + ((ix + .5) cell, (iy + .5) cell).
    np.testing.assert_allclose(grid.cell_to_world([2, 5]), [-1.0 + 5.5 * CELL, 3.0 + 2.5 * CELL])
    iyx = np.array([[0, 0], [19, 39], [7, 11]])
    np.testing.assert_array_equal(grid.world_to_cell(grid.cell_to_world(iyx)), iyx)
    assert not grid.is_navigable([-1.01, 3.5])  # off the grid
    assert grid.island_of([5.0, 5.0]) == 0


def test_erosion_by_robot_radius_in_a_corridor():
    # A 1.0 m wide corridor eroded by 0.25 m leaves a 0.5 m wide navigable strip.
    grid = NavGrid.from_free_mask(room(4.0, 1.0), origin=(0, 0), cell=CELL, robot_radius=0.25)
    cols = grid.navigable[:, 40]
    assert cols.sum() == round(0.5 / CELL)
    ys = grid.cell_to_world(np.stack([np.arange(20), np.full(20, 40)], axis=-1))[:, 1]
    assert ys[cols].min() >= 0.25 and ys[cols].max() <= 0.75
    assert grid.free_area_m2 == pytest.approx(4.0)
    assert grid.navigable_area_m2 == pytest.approx(3.5 * 0.5)
    # Clearance is the distance from the cell centre to the wall.
    assert grid.clearance[10, 40] == pytest.approx(1.0 - 0.525)


def two_rooms(door: bool) -> np.ndarray:
    free = room(6.0, 3.0)
    free[:, 60] = False  # a wall at x = 3 m
    if door:
        free[20:40, 60] = True  # a 1.0 m door
    return free


def test_islands_and_unreachable_is_infinite():
    grid = NavGrid.from_free_mask(two_rooms(door=False), origin=(0, 0), cell=CELL, robot_radius=0.25)
    assert grid.num_islands == 2
    np.testing.assert_allclose(grid.island_areas[1:].sum(), grid.navigable_area_m2)
    left, right = grid.island_of([[1.0, 1.5], [5.0, 1.5]])
    assert left != right and left > 0 and right > 0
    field = grid.geodesic_field([1.0, 1.5])
    assert np.all(np.isinf(field[grid.islands == right]))
    assert np.all(np.isinf(field[~grid.navigable]))
    assert np.isinf(grid.geodesic_distance(field, [5.0, 1.5]))
    assert np.isinf(grid.geodesic_distance(field, [-3.0, 1.5]))  # off the grid
    assert grid.shortest_path([1.0, 1.5], [5.0, 1.5]).shape == (0, 2)
    with pytest.raises(ValueError, match="not on a navigable cell"):
        grid.geodesic_field([3.0, 1.5])
    connected = NavGrid.from_free_mask(two_rooms(door=True), origin=(0, 0), cell=CELL, robot_radius=0.25)
    assert connected.num_islands == 1


def test_geodesic_equals_euclidean_in_an_empty_room():
    grid = NavGrid.from_free_mask(room(8.0, 6.0), origin=(0, 0), cell=CELL, robot_radius=0.25)
    goal = np.array([2.13, 4.37])
    field = grid.geodesic_field(goal)
    centres = cell_centres(grid)
    euclid = np.linalg.norm(centres - goal, axis=-1)
    nav = grid.navigable
    assert np.all(np.isfinite(field[nav]))
    assert np.max(np.abs(field[nav] - euclid[nav])) <= CELL


def test_geodesic_never_shorter_than_euclidean():
    rng = np.random.default_rng(3)
    free = room(10.0, 8.0)
    for _ in range(25):  # random box obstacles
        x, y = rng.integers(0, 180), rng.integers(0, 140)
        w, h = rng.integers(4, 30, size=2)
        free[y:y + h, x:x + w] = False
    grid = NavGrid.from_free_mask(free, origin=(0, 0), cell=CELL, robot_radius=0.2)
    goal = grid.sample_navigable(rng, 1, island=grid.largest_island())[0]
    field = grid.geodesic_field(goal)
    euclid = np.linalg.norm(cell_centres(grid) - goal, axis=-1)
    finite = np.isfinite(field)
    assert finite.sum() > 1000
    # Fast marching is second order; allow one cell of numerical undershoot.
    assert np.all(field[finite] >= euclid[finite] - CELL)


def test_geodesic_around_a_wall_matches_analytic_detour():
    # A thin wall from y = 0 to y = 6 at x = 5 in a 10 x 10 m room; robot radius 0
    # so the shortest path bends exactly at the wall's end.
    free = room(10.0, 10.0)
    free[:120, 100] = False  # cells x in [5.00, 5.05), y in [0, 6.0)
    grid = NavGrid.from_free_mask(free, origin=(0, 0), cell=CELL, robot_radius=0.0)
    goal, start = np.array([3.0, 2.0]), np.array([7.0, 2.0])
    tip_left, tip_right = np.array([5.0, 6.0]), np.array([5.05, 6.0])
    analytic = np.linalg.norm(goal - tip_left) + CELL + np.linalg.norm(tip_right - start)
    field = grid.geodesic_field(goal)
    got = float(grid.geodesic_distance(field, start))
    assert got == pytest.approx(analytic, rel=0.02)
    assert got > np.linalg.norm(start - goal) * 2  # really goes around
    path = grid.shortest_path(start, goal)
    assert grid.path_length(path) == pytest.approx(analytic, rel=0.02)


def assert_path_navigable(grid: NavGrid, path: np.ndarray):
    assert len(path) >= 2
    assert np.all(grid.is_navigable(path))
    for a, b in zip(path[:-1], path[1:]):
        t = np.linspace(0.0, 1.0, int(np.linalg.norm(b - a) / (0.05 * grid.cell)) + 2)
        assert np.all(grid.is_navigable(a + t[:, None] * (b - a)))


def test_shortest_path_points_and_segments_are_navigable():
    free = two_rooms(door=True)
    free[5:25, 20:30] = False  # a box in the left room
    grid = NavGrid.from_free_mask(free, origin=(0, 0), cell=CELL, robot_radius=0.25)
    start, goal = np.array([0.4, 0.4]), np.array([5.6, 2.6])
    path = grid.shortest_path(start, goal)
    np.testing.assert_allclose(path[0], start)
    np.testing.assert_allclose(path[-1], goal)
    assert_path_navigable(grid, path)
    field = grid.geodesic_field(goal)
    geo = float(grid.geodesic_distance(field, start))
    # String-pulled path and fast-marching field agree on the length.
    assert grid.path_length(path) == pytest.approx(geo, rel=0.03)
    assert grid.path_length(path) >= np.linalg.norm(goal - start)


def test_sample_navigable_respects_clearance_island_and_is_uniform():
    grid = NavGrid.from_free_mask(two_rooms(door=False), origin=(0, 0), cell=CELL, robot_radius=0.25)
    rng = np.random.default_rng(0)
    pts = grid.sample_navigable(rng, 4000)
    assert pts.shape == (4000, 2)
    assert np.all(grid.is_navigable(pts))
    # Both rooms have the same navigable area: about half the points in each.
    assert abs(np.mean(pts[:, 0] < 3.0) - 0.5) < 0.05
    right = int(grid.island_of([5.0, 1.5]))
    on_right = grid.sample_navigable(rng, 500, island=right)
    assert np.all(grid.island_of(on_right) == right)
    clear = grid.sample_navigable(rng, 500, clearance=1.0)
    walls_dist = np.minimum.reduce([clear[:, 1], 3.0 - clear[:, 1], np.abs(clear[:, 0] - 3.025)])
    assert walls_dist.min() >= 1.0 - CELL
    with pytest.raises(ValueError, match="clearance"):
        grid.sample_navigable(rng, 1, clearance=2.0)


def box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


def test_build_navgrid_from_a_mesh():
    floor = box([0, 0, -0.1], [6, 4, 0.0])
    low_box = box([1, 1, 0], [1.5, 1.5, 0.3])  # under the camera's view, still an obstacle
    tall_box = box([3, 1, 0], [4, 2, 2.5])  # closed volume taller than the band
    high_shelf = box([1, 3, 1.8], [2, 3.5, 1.9])  # above the robot: drives under it
    table_top = box([4.5, 3, 1.0], [5.5, 3.8, 1.05])  # in the band: blocks
    wall = trimesh.Trimesh([[0, 2.5, 0], [2, 2.5, 0], [2, 2.5, 2.5], [0, 2.5, 2.5]], [[0, 1, 2], [0, 2, 3]])  # one-sided
    mesh = trimesh.util.concatenate([floor, low_box, tall_box, high_shelf, table_top, wall])
    grid = build_navgrid(mesh, cell=CELL, robot_radius=0.25)
    assert grid.floor_z == pytest.approx(0.0, abs=1e-6)
    blocked = 0.25 + 1.0 + 0.8  # footprints of the low box, tall box and table top
    assert grid.free_area_m2 == pytest.approx(24.0 - blocked, abs=0.4)  # wall line ~0.1 m² + edges
    for xy, expected in [([1.25, 1.25], False), ([3.5, 1.5], False), ([1.5, 3.25], True),
                         ([5.0, 3.4], False), ([2.5, 0.5], True)]:
        iy, ix = grid.world_to_cell(xy)
        assert grid.free[iy, ix] == expected, xy
    # The zero-thickness wall on the grid line y = 2.5 blocks the cells on one side of it.
    below, above = grid.world_to_cell([[1.0, 2.475], [1.0, 2.525]])
    assert not (grid.free[tuple(below)] and grid.free[tuple(above)])
    assert np.all(~grid.free[below[0], 1:40] | ~grid.free[above[0], 1:40])
    assert not grid.free[grid.world_to_cell([-0.2, 1.0])[0], 0]  # off the floor


def test_build_navgrid_rejects_meshes_without_floor():
    wall = trimesh.Trimesh([[0, 0, 0], [2, 0, 0], [2, 0, 2], [0, 0, 2]], [[0, 1, 2], [0, 2, 3]])
    with pytest.raises(FalconInputError, match="no floor"):
        build_navgrid(wall)
    with pytest.raises(FalconInputError, match="empty"):
        build_navgrid(trimesh.Trimesh())


def test_build_navgrid_on_simple_room(shared_scenes):
    mesh = trimesh.load(shared_scenes / "simple_room.glb", force="mesh")  # z-up file
    grid = build_navgrid(mesh)
    assert grid.floor_z == pytest.approx(0.145, abs=0.01)
    # 10.5 x 10.8 m floor minus the 2 x 2 m box and the 1.4 x 1.4 m table.
    assert grid.free_area_m2 == pytest.approx(10.53 * 10.85 - 4.0 - 1.96, rel=0.03)
    assert grid.num_islands == 1
    assert not grid.is_navigable([0.25, 0.25])  # under the table top at 1.1 m


def test_paths_never_cut_blocked_corners():
    # Sharp corners (robot radius 0) and diagonal-only gaps: the worst case for 8-connected paths.
    rng = np.random.default_rng(7)
    free = room(6.0, 6.0)
    for _ in range(60):
        x, y = rng.integers(0, 115, size=2)
        free[y:y + rng.integers(2, 8), x:x + rng.integers(2, 8)] = False
    free[60:62, 60:62] = [[True, False], [False, True]]  # a vertex-only touch
    grid = NavGrid.from_free_mask(free, origin=(0, 0), cell=CELL, robot_radius=0.0)
    island = grid.largest_island()
    pts = grid.sample_navigable(rng, 40, island=island)
    for start, goal in zip(pts[::2], pts[1::2]):
        path = grid.shortest_path(start, goal)
        assert all(grid.segment_is_navigable(a, b) for a, b in zip(path[:-1], path[1:]))
        assert_path_navigable(grid, path)

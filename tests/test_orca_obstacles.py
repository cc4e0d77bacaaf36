"""ORCA with static obstacles: RVO2 conventions, grid conversion, obstacles never crossed."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon

from falcon.sim.navigation.navgrid import NavGrid
from falcon.sim.crowd.obstacles import ObstaclePack, ObstacleSet, obstacles_for_navgrid, obstacles_from_grid
from falcon.sim.crowd.orca import OrcaParams, advance_positions, orca_step
from falcon.errors import FalconInputError

DT = 0.25
ROOM = np.array([[-4.0, -3.0], [-4.0, 3.0], [4.0, 3.0], [4.0, -3.0]])  # clockwise: free inside


def box(cx, cy, w, h):
    """Counter-clockwise (solid) rectangle."""
    return np.array([[cx - w / 2, cy - h / 2], [cx + w / 2, cy - h / 2], [cx + w / 2, cy + h / 2], [cx - w / 2, cy + h / 2]])


def signed_area(p):
    return 0.5 * float(np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(p[:, 1], np.roll(p[:, 0], -1)))


def wall_gap(pos, polys, radius):
    """Smallest distance from any agent disc to any obstacle boundary (negative = penetration / inside)."""
    worst = np.inf
    for poly in polys:
        shape = Polygon(poly) if len(poly) > 2 else None
        for p in pos.reshape(-1, 2):
            pt = Point(p)
            if len(poly) == 2:
                d = _seg_dist(p, poly[0], poly[1])
            else:
                d = shape.exterior.distance(pt)
                solid_inside = signed_area(poly) > 0
                if shape.contains(pt) == solid_inside:
                    d = -d  # centre inside the solid side
            worst = min(worst, d - radius)
    return worst


def _seg_dist(p, a, b):
    t = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0, 1)
    return float(np.linalg.norm(p - (a + t * (b - a))))


def run_towards(start, goal, polys, radius=0.3, speed=1.0, steps=80, params=OrcaParams()):
    obstacles = ObstacleSet.from_polygons(polys)
    pos, vel = np.array([start], float), np.zeros((1, 2))
    traj = [pos.copy()]
    for _ in range(steps):
        to_goal = goal - pos
        d = np.linalg.norm(to_goal, axis=1, keepdims=True)
        pref = np.where(d > speed * DT, to_goal / np.maximum(d, 1e-12) * speed, to_goal / DT)
        vel = orca_step(pos, vel, pref, radius, speed, obstacles=obstacles, params=params)
        pos = advance_positions(pos, vel, DT)
        traj.append(pos.copy())
    return np.concatenate(traj)


def test_polygon_conventions():
    s = ObstacleSet.from_polygons([box(0, 0, 1, 1), ROOM, np.array([[2.0, 2.0], [3.0, 2.0]])])
    # RVO2's tree cuts the room walls where the box's and the segment's edge lines cross them.
    assert s.n_vertices > 10
    assert len(s.node_vertex) == s.n_vertices  # every (cut) edge is one tree node
    loops = s.polygons()
    assert any(len(loop) == 2 for loop in loops)  # the two-sided segment
    # Convexity: the box corners are convex, the room's corners are not (seen from inside), segment ends are.
    box_v = np.flatnonzero(np.isin(s.point[:, 0], [-0.5, 0.5]) & np.isin(s.point[:, 1], [-0.5, 0.5]))
    assert s.convex[box_v].all()
    room_v = np.flatnonzero(np.isin(s.point[:, 0], [-4.0, 4.0]) & np.isin(s.point[:, 1], [-3.0, 3.0]))
    assert len(room_v) == 4 and not s.convex[room_v].any()
    np.testing.assert_allclose(np.linalg.norm(s.unit_dir, axis=1), 1.0)
    assert (s.prev[s.next] == np.arange(s.n_vertices)).all()


def test_bad_polygon_raises():
    with pytest.raises(FalconInputError, match="polygon 1"):
        ObstacleSet.from_polygons([box(0, 0, 1, 1), np.array([[0.0, 0.0]])])


def test_agent_stops_at_a_wall_it_is_driven_into():
    wall = box(2.0, 0.0, 1.0, 4.0)
    traj = run_towards([0.0, 0.0], np.array([5.0, 0.0]), [wall], steps=40)
    assert wall_gap(traj, [wall], 0.3) > -1e-6
    assert traj[-1, 0] < 1.5 - 0.3 + 1e-6


def test_agent_slides_past_a_corner_without_touching_it():
    # Heading straight would clip the box's corner by 0.2 m: ORCA slides it over the corner.
    wall = box(0.0, 0.0, 1.0, 1.0)
    traj = run_towards([-3.0, 0.6], np.array([3.0, 0.6]), [ROOM, wall], steps=60)
    assert wall_gap(traj, [ROOM, wall], 0.3) > -1e-6
    assert traj[:, 1].max() > 0.8 - 1e-6  # it had to go over the top edge (0.5 m + radius)
    np.testing.assert_allclose(traj[-1], [3.0, 0.6], atol=0.05)


def test_enclosing_room_keeps_the_agent_in():
    traj = run_towards([0.0, 0.0], np.array([9.0, 7.0]), [ROOM], steps=60)
    assert wall_gap(traj, [ROOM], 0.3) > -1e-6
    assert np.abs(traj[:, 0]).max() <= 4.0 - 0.3 + 1e-6 and np.abs(traj[:, 1]).max() <= 3.0 - 0.3 + 1e-6


def test_two_sided_segment_blocks_from_both_sides():
    seg = np.array([[0.0, -2.0], [0.0, 2.0]])
    for start, goal in (([-1.0, 0.0], [1.0, 0.0]), ([1.0, 0.0], [-1.0, 0.0])):
        traj = run_towards(start, np.array(goal), [seg], steps=30)
        assert np.sign(traj[:, 0]).min() == np.sign(traj[:, 0]).max()  # never crosses x = 0
        assert wall_gap(traj, [seg], 0.3) > -1e-6


def test_non_convex_corner_is_not_crossed():
    ell = np.array([[0, 0], [2, 0], [2, 0.4], [0.4, 0.4], [0.4, 2], [0, 2]], float)  # counter-clockwise L
    traj = run_towards([1.5, 1.5], np.array([-1.0, -1.0]), [ell], steps=60)
    assert wall_gap(traj, [ell], 0.3) > -1e-6


def test_pack_of_different_scenes_in_one_call():
    a = ObstacleSet.from_polygons([box(1.0, 0.0, 0.5, 4.0)])
    b = ObstacleSet.from_polygons([box(-1.0, 0.0, 0.5, 4.0)])
    pack = ObstaclePack.from_sets([a, b])
    pos = np.zeros((3, 1, 2))
    pref = np.array([[[1.0, 0.0]], [[1.0, 0.0]], [[-1.0, 0.0]]])
    params = OrcaParams(time_horizon_obst=1.0)
    new = orca_step(pos, np.zeros_like(pos), pref, 0.3, 1.0, obstacles=pack, obstacle_index=[0, 1, 1], params=params)
    # Wall face 0.75 m ahead, disc 0.3 m: at most (0.75 - 0.3) / 1 s towards it.
    np.testing.assert_allclose(new[0, 0], [0.45, 0.0], atol=1e-12)
    np.testing.assert_allclose(new[1, 0], [1.0, 0.0], atol=1e-12)  # scene b's wall is behind
    np.testing.assert_allclose(new[2, 0], [-0.45, 0.0], atol=1e-12)  # and ahead when going left
    for k, s in enumerate([a, b, b]):
        np.testing.assert_allclose(new[k], orca_step(pos[k], np.zeros((1, 2)), pref[k], 0.3, 1.0, obstacles=s,
                                                     params=params))


def test_grid_conversion_orientation_and_shape():
    free = np.zeros((60, 80), bool)
    free[5:55, 5:75] = True  # room 3.5 x 2.5 m at 0.05 m cells
    free[20:30, 30:50] = False  # a 1.0 x 0.5 m table
    polys = obstacles_from_grid(free, (10.0, -2.0), 0.05)
    assert len(polys) == 2
    areas = sorted(signed_area(p) for p in polys)
    assert areas[0] == pytest.approx(-3.5 * 2.5, rel=1e-9)  # enclosing boundary, clockwise
    assert areas[1] == pytest.approx(1.0 * 0.5, rel=1e-9)  # solid obstacle, counter-clockwise
    table = max(polys, key=signed_area)
    np.testing.assert_allclose(table.min(0), [10.0 + 1.5, -2.0 + 1.0], atol=1e-9)
    np.testing.assert_allclose(table.max(0), [10.0 + 2.5, -2.0 + 1.5], atol=1e-9)
    assert [len(p) for p in polys] == [4, 4]  # simplified to the corners


def test_grid_conversion_smooths_a_slanted_wall():
    iy, ix = np.mgrid[0:80, 0:80]
    free = (ix > 2) & (iy > 2) & (ix < 77) & (iy < 77) & (iy < ix + 20)  # a 45 degree wall
    polys = obstacles_from_grid(free, (0.0, 0.0), 0.05)
    assert len(polys) == 1 and len(polys[0]) <= 8  # the staircase became one slanted edge


def test_navgrid_obstacles_drop_unreachable_pockets():
    free = np.zeros((60, 60), bool)
    free[5:55, 5:55] = True
    free[20:40, 20:40] = False
    free[27:33, 27:33] = True  # a free pocket inside the solid block, unreachable
    grid = NavGrid.from_free_mask(free, (0.0, 0.0), 0.05)
    assert len(obstacles_from_grid(free, grid.origin, grid.cell)) == 3
    assert len(obstacles_for_navgrid(grid)) == 2


def test_edge_deferring_to_a_covered_neighbour_still_gets_a_line():
    """A box edge cut by RVO2's k-d tree where a segment crosses it (hypothesis found this scene).

    The upper piece's nearest boundary is a foreign leg, so it defers to the lower piece, which the
    segment's line covers. RVO2 emits no line for either and the agent steps 1 cm into the box.
    """
    segment = np.array([[-0.07578356, -0.20377311], [-1.70228494, 1.10480614]])
    solid = np.array([[-1.55185196, 0.1795807], [-1.15775843, 0.1795807], [-1.15775843, 1.6621498], [-1.55185196, 1.6621498]])
    polys = [ROOM, solid, segment]
    p, vel = np.array([-0.76399554, 0.75428011]), np.array([0.74022549, -0.87847592])
    pref = np.array([-0.41378524, 1.03095324])
    radius, speed = 0.30102154385560304, 1.333267229998326
    params = OrcaParams(time_horizon_obst=2.9402153711596655, time_step=DT)
    assert wall_gap(p[None], polys, radius) > 0.01
    new = orca_step(p[None], vel[None], pref[None], radius, speed, obstacles=ObstacleSet.from_polygons(polys),
                    params=params)
    assert wall_gap(advance_positions(p[None], new, DT), polys, radius) > -1e-6


@st.composite
def obstacle_scenes(draw):
    """A room with random boxes and segments, an agent outside them with a random preference."""
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    polys = [ROOM]
    for _ in range(rng.integers(1, 6)):
        polys.append(box(*rng.uniform([-3, -2], [3, 2]), *rng.uniform(0.2, 2.0, 2)))
    if rng.random() < 0.5:
        a = rng.uniform([-3, -2], [3, 2])
        polys.append(np.array([a, a + rng.uniform(-2, 2, 2)]))
    radius = rng.uniform(0.15, 0.4)
    for _ in range(100):
        p = rng.uniform([-3.5, -2.5], [3.5, 2.5])
        if wall_gap(p[None], polys, radius) > 0.01:
            break
    else:
        p = None
    speed = rng.uniform(0.3, 1.5)
    vel = rng.normal(0, 1, 2)
    vel *= speed * rng.uniform(0, 1) / np.linalg.norm(vel)
    return polys, p, vel, rng.normal(0, 2, 2), radius, speed, rng.uniform(DT, 3.0)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(obstacle_scenes())
def test_property_obstacles_never_crossed_and_speed_bounded(scene):
    polys, p, vel, pref, radius, speed, tho = scene
    if p is None:
        return
    params = OrcaParams(time_horizon_obst=tho, time_step=DT)
    new = orca_step(p[None], vel[None], pref[None], radius, speed, obstacles=ObstacleSet.from_polygons(polys),
                    params=params)
    assert np.linalg.norm(new) <= speed * (1 + 1e-9)
    after = advance_positions(p[None], new, DT)
    assert wall_gap(after, polys, radius) > -1e-6

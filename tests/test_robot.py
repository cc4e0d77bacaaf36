"""Robot motion (SPEC §1): turns, forward steps, sliding along walls, never off the grid; swept human contact."""

from __future__ import annotations

import math

import numpy as np
import pytest

from falcon.sim.navigation.navgrid import NavGrid
from falcon.sim.robot import (
    FORWARD,
    STOP,
    TURN_LEFT,
    TURN_RIGHT,
    RobotConfig,
    RobotMotion,
    human_collisions,
    step_robot,
    swept_min_distance,
)
from falcon.errors import FalconInputError

CELL = 0.05
CFG = RobotConfig()


def room(w=4.0, h=4.0):
    """An empty w x h m room: the grid border is the wall; navigable is 0.25 m inside it."""
    free = np.ones((round(h / CELL), round(w / CELL)), bool)
    return NavGrid.from_free_mask(free, origin=(0.0, 0.0), cell=CELL, robot_radius=0.25)


def nav_edge(grid, axis="y"):
    """Largest navigable cell-centre coordinate along y in the room's middle column."""
    rows = np.flatnonzero(grid.navigable[:, grid.shape[1] // 2])
    return grid.cell_to_world(np.array([rows[-1], grid.shape[1] // 2]))[1]


def step1(grid, pose, action):
    poses, slid = step_robot(np.array([pose], float), np.array([action]), [grid], np.array([0]), CFG)
    return poses[0], bool(slid[0])


def test_turns_and_stop():
    g = room()
    p, s = step1(g, (2.0, 2.0, 0.0), TURN_LEFT)
    assert p == pytest.approx([2.0, 2.0, math.radians(10)]) and not s
    p, s = step1(g, (2.0, 2.0, 0.0), TURN_RIGHT)
    assert p == pytest.approx([2.0, 2.0, -math.radians(10)])
    p, _ = step1(g, (2.0, 2.0, math.pi - math.radians(5)), TURN_LEFT)
    assert p[2] == pytest.approx(-math.pi + math.radians(5))  # wrapped to [-pi, pi)
    p, s = step1(g, (2.0, 2.0, 0.3), STOP)
    assert p == pytest.approx([2.0, 2.0, 0.3]) and not s
    # 36 left turns make a full circle.
    poses = np.array([[2.0, 2.0, 0.0]])
    for _ in range(36):
        poses, _ = step_robot(poses, np.array([TURN_LEFT]), [g], np.array([0]), CFG)
    assert abs(math.remainder(poses[0, 2], 2 * math.pi)) < 1e-9


def test_free_forward_step_is_exact():
    g = room()
    for yaw in np.linspace(-math.pi, math.pi, 13):
        p, s = step1(g, (2.0, 2.0, yaw), FORWARD)
        assert np.hypot(p[0] - 2.0, p[1] - 2.0) == pytest.approx(0.25)
        assert math.atan2(p[1] - 2.0, p[0] - 2.0) == pytest.approx(math.remainder(yaw, 2 * math.pi), abs=1e-9) or yaw in (-math.pi, math.pi)
        assert not s


def test_head_on_into_wall_stops_at_wall_and_flags():
    g = room()
    y_edge = nav_edge(g)
    p, s = step1(g, (2.0, y_edge - 0.1, math.pi / 2), FORWARD)
    assert s
    assert g.is_navigable(p[:2])
    assert p[0] == pytest.approx(2.0)
    assert y_edge - CELL / 2 <= p[1] <= y_edge + CELL / 2  # up to the wall (its last cell), not through it


@pytest.mark.parametrize("angle_deg", [20, 45, 60, 80])
def test_slides_along_axis_wall_keeping_tangential_part(angle_deg):
    g = room()
    y_edge = nav_edge(g)
    yaw = math.radians(angle_deg)
    p, s = step1(g, (1.0, y_edge, yaw), FORWARD)  # touching the wall, heading into it
    assert s and g.is_navigable(p[:2])
    assert p[0] - 1.0 == pytest.approx(0.25 * math.cos(yaw), abs=1e-6)  # the tangential part, whole
    assert p[1] == pytest.approx(y_edge, abs=CELL)
    assert p[2] == yaw  # sliding does not turn the robot


@pytest.mark.parametrize("wall_deg", [10, 30, 45])
@pytest.mark.parametrize("incidence_deg", [20, 45, 80])
def test_slides_along_slanted_wall(wall_deg, incidence_deg):
    # Free below the line y = 2 + x tan(wall); the robot walks into it along the wall for 10 steps.
    n = 160
    iy, ix = np.mgrid[0:n, 0:n]
    tan_w = math.tan(math.radians(wall_deg))
    g = NavGrid.from_free_mask((iy + 0.5) * CELL < 2.0 + (ix + 0.5) * CELL * tan_w, (0.0, 0.0), CELL, 0.25)
    along_dir = np.array([math.cos(math.radians(wall_deg)), math.sin(math.radians(wall_deg))])
    normal = np.array([along_dir[1], -along_dir[0]])  # away from the wall
    wall_point = np.array([3.0, 2.0 + 3.0 * tan_w])
    start = wall_point + 0.3 * normal  # just off the eroded boundary (0.25 m from the wall)
    assert g.is_navigable(start)
    poses = np.array([[*start, math.radians(wall_deg + incidence_deg)]])
    progress = []
    for _ in range(10):
        new, slid = step_robot(poses, np.array([FORWARD]), [g], np.array([0]), CFG)
        assert g.is_navigable(new[0, :2])
        progress.append((new[0, :2] - poses[0, :2]) @ along_dir)
        poses = new
    assert slid[0]
    # After the first steps the robot rides the wall: each step keeps (about) the tangential part.
    tangential = CFG.forward_step * math.cos(math.radians(incidence_deg))
    assert np.mean(progress[2:]) == pytest.approx(tangential, rel=0.15)
    gap = (poses[0, :2] - wall_point) @ normal
    assert 0.25 - CELL <= gap <= 0.25 + 2 * CELL  # stays against the wall, never through it


def random_obstacle_grid(seed, n=100):
    rng = np.random.default_rng(seed)
    free = np.ones((n, n), bool)
    for _ in range(12):
        y, x = rng.integers(0, n, 2)
        h, w = rng.integers(2, 25, 2)
        free[y : y + h, x : x + w] = False
    return NavGrid.from_free_mask(free, origin=(-1.0, 2.0), cell=CELL, robot_radius=0.25)


def test_random_walks_never_leave_navigable_cells():
    grids = [random_obstacle_grid(1), random_obstacle_grid(2), room(3.0, 2.0)]
    rng = np.random.default_rng(0)
    b = 24
    scene = np.arange(b) % len(grids)
    starts = np.concatenate([grids[s].sample_navigable(rng, 1, island=grids[s].largest_island()) for s in scene])
    poses = np.concatenate([starts, rng.uniform(-math.pi, math.pi, (b, 1))], axis=1)
    motion = RobotMotion(grids, CFG)
    n_slid = 0
    for _ in range(400):
        actions = rng.choice([FORWARD, FORWARD, FORWARD, TURN_LEFT, TURN_RIGHT], size=b)
        new, slid = motion.step(poses, actions, scene)
        for s, g in enumerate(grids):
            rows = scene == s
            assert g.is_navigable(new[rows, :2]).all()
            # Sliding keeps the robot on its island: it never jumps a gap.
            assert (g.island_of(new[rows, :2]) == g.island_of(poses[rows, :2])).all()
        step_len = np.linalg.norm(new[:, :2] - poses[:, :2], axis=1)
        assert np.all(step_len <= CFG.forward_step + 1e-9)
        assert not np.any(slid & (actions != FORWARD))
        free_fwd = (actions == FORWARD) & ~slid
        np.testing.assert_allclose(step_len[free_fwd], CFG.forward_step)
        n_slid += slid.sum()
        poses = new
    assert n_slid > 50  # the walks did hit walls


def test_scene_index_picks_the_grid():
    small, big = room(1.0, 1.0), room(4.0, 4.0)
    poses = np.array([[0.5, 0.5, 0.0], [0.5, 0.5, 0.0]])
    new, slid = step_robot(poses, np.array([FORWARD, FORWARD]), [small, big], np.array([0, 1]), CFG)
    assert slid.tolist() == [True, False]
    assert new[1, 0] == pytest.approx(0.75)
    assert new[0, 0] < 0.76 and small.is_navigable(new[0, :2])


def test_bad_config_and_inputs():
    with pytest.raises(FalconInputError, match="forward_step"):
        RobotConfig(forward_step=0.0)
    with pytest.raises(FalconInputError, match="turn_angle_deg"):
        RobotConfig(turn_angle_deg=270)
    with pytest.raises(FalconInputError, match="substep"):
        RobotConfig(substep=1.0)
    eroded_more = NavGrid.from_free_mask(np.ones((20, 20), bool), (0, 0), CELL, robot_radius=0.3)
    with pytest.raises(FalconInputError, match="radius"):
        RobotMotion([eroded_more], CFG)
    with pytest.raises(ValueError, match="actions"):
        step_robot(np.zeros((1, 3)), np.array([7]), [room()], np.array([0]), CFG)
    assert CFG.speed == pytest.approx(1.0)


def test_swept_check_catches_a_pass_through():
    # The robot walks +x by 0.25 m while a fast human crosses its path along -y:
    # at both ends they are > 0.55 m apart, in the middle they overlap.
    p0, p1 = np.array([[0.0, 0.0]]), np.array([[0.25, 0.0]])
    q0, q1 = np.array([[[0.125, 0.8]]]), np.array([[[0.125, -0.8]]])
    ends = min(np.linalg.norm(q0 - p0[:, None], axis=-1).min(), np.linalg.norm(q1 - p1[:, None], axis=-1).min())
    assert ends > 0.55
    d = swept_min_distance(p0, p1, q0, q1)
    assert d[0, 0] == pytest.approx(0.0, abs=1e-12)
    assert human_collisions(p0, p1, q0, q1, np.array([[True]])).tolist() == [[True]]
    assert human_collisions(p0, p1, q0, q1, np.array([[False]])).tolist() == [[False]]


def test_swept_distance_matches_dense_sampling():
    rng = np.random.default_rng(0)
    b, m = 50, 6
    p0, p1 = rng.normal(size=(b, 2)), rng.normal(size=(b, 2))
    q0, q1 = rng.normal(size=(b, m, 2)), rng.normal(size=(b, m, 2))
    q1[0, 0] = q0[0, 0] + (p1[0] - p0[0])  # same velocity: constant distance
    ts = np.linspace(0, 1, 20001)[:, None, None, None]
    rel = (q0 + ts * (q1 - q0)) - (p0 + ts[..., 0, :, :] * (p1 - p0))[:, :, None, :]
    dense = np.linalg.norm(rel, axis=-1).min(axis=0)
    got = swept_min_distance(p0, p1, q0, q1)
    assert np.all(got <= dense + 1e-12)
    np.testing.assert_allclose(got, dense, atol=1e-3)
    hit = human_collisions(p0, p1, q0, q1, np.ones((b, m), bool))
    np.testing.assert_array_equal(hit, got < 0.55)

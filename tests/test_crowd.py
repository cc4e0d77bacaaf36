"""The batched crowd: paths, rests, futures, partial resets, robot avoidance."""

from __future__ import annotations

import numpy as np
import pytest

from falcon.sim.crowd.crowd import DONE, REST, WALK_TO_GOAL1, Crowd, CrowdConfig
from falcon.sim.navigation.navgrid import NavGrid
from falcon.sim.crowd.obstacles import ObstacleSet, obstacles_for_navgrid
from falcon.errors import FalconInputError

DT = 0.25
CELL = 0.05


def room(width=6.0, height=4.0, wall_x=None, door=(1.5, 2.5)):
    """A walled room (0.1 m walls), optionally split by a wall at x = wall_x with a door spanning y in door."""
    nx, ny = int(round(width / CELL)), int(round(height / CELL))
    free = np.zeros((ny, nx), bool)
    free[2:-2, 2:-2] = True
    if wall_x is not None:
        c = int(round(wall_x / CELL))
        free[:, c - 1: c + 1] = False
        free[int(door[0] / CELL): int(door[1] / CELL), c - 1: c + 1] = True
    grid = NavGrid.from_free_mask(free, (0.0, 0.0), CELL)
    return grid, ObstacleSet.from_polygons(obstacles_for_navgrid(grid))


def make(grid, obstacles, waypoints, speeds, cfg=None, num_envs=1, env=0, seed=0):
    crowd = Crowd(num_envs, 6, cfg or CrowdConfig(rest_range_s=(0.0, 0.0)))
    crowd.reset([env], [grid], [obstacles], [np.asarray(waypoints, float)], [np.asarray(speeds, float)],
                np.random.default_rng(seed))
    return crowd


def test_lone_human_walks_both_legs_and_futures_are_exact():
    grid, obs = room()
    wps = [[[0.6, 0.6], [5.0, 3.0], [1.0, 3.2]]]
    crowd = make(grid, obs, wps, [1.1])
    assert crowd.mask[0].tolist() == [True] + [False] * 5
    for _ in range(60):
        fut = crowd.futures(5, DT)
        walked = []
        for _ in range(5):
            crowd.step(DT)
            walked.append(crowd.positions[0, 0].copy())
        # Unobstructed, the human is exactly where its time-indexed future said.
        np.testing.assert_allclose(np.array(walked), fut[0, 0], atol=1e-9)
        if crowd.phase[0, 0] == DONE:
            break
    assert crowd.phase[0, 0] == DONE
    np.testing.assert_allclose(crowd.positions[0, 0], [1.0, 3.2], atol=1e-9)
    assert np.linalg.norm(crowd.velocities[0, 0]) <= 1.1 + 1e-9
    # Futures of a finished human stay put; absent humans are zeros under a False mask.
    fut = crowd.futures(5, DT)
    np.testing.assert_allclose(fut[0, 0], np.tile([1.0, 3.2], (5, 1)), atol=1e-12)
    assert (fut[0, 1:] == 0).all() and not crowd.mask[0, 1:].any()


def test_rest_at_goal_one_then_continue():
    grid, obs = room()
    wps = [[[1.0, 2.0], [2.0, 2.0], [3.0, 2.0]]]  # 1 m legs at 1 m/s
    crowd = make(grid, obs, wps, [1.0], CrowdConfig(rest_range_s=(1.0, 1.0)))
    fut = crowd.futures(12, DT)
    # 4 steps walking, 4 steps (1 s) resting on goal 1, then on to goal 2.
    np.testing.assert_allclose(fut[0, 0, 3], [2.0, 2.0], atol=1e-9)
    np.testing.assert_allclose(fut[0, 0, 7], [2.0, 2.0], atol=1e-9)
    np.testing.assert_allclose(fut[0, 0, 8], [2.25, 2.0], atol=1e-9)
    phases = []
    for _ in range(12):
        crowd.step(DT)
        phases.append(int(crowd.phase[0, 0]))
    assert phases[:3] == [WALK_TO_GOAL1] * 3 and REST in phases and phases[-1] == DONE
    assert phases.count(REST) == 4
    np.testing.assert_allclose(crowd.positions[0, 0], [3.0, 2.0], atol=1e-9)


def test_rest_times_drawn_in_range():
    grid, obs = room()
    wps = [[[1.0, 1.0 + 0.5 * k], [2.0, 1.0 + 0.5 * k], [3.0, 1.0 + 0.5 * k]] for k in range(5)]
    crowd = make(grid, obs, wps, [1.0] * 5, CrowdConfig(rest_range_s=(0.5, 2.0)), seed=3)
    rest = crowd.rest[0, :5]
    assert ((rest >= 0.5) & (rest <= 2.0)).all() and np.ptp(rest) > 0


def test_path_goes_through_the_door_and_never_through_the_wall():
    grid, obs = room(wall_x=3.0, door=(2.5, 3.5))
    wps = [[[1.0, 0.8], [5.0, 0.8], [5.0, 1.5]]]
    crowd = make(grid, obs, wps, [1.0])
    path = crowd.planned_path(0, 0)
    assert len(path) > 3  # start, around the door frame, goal 1, goal 2
    xs = []
    for _ in range(80):
        crowd.step(DT)
        p = crowd.positions[0, 0].copy()
        xs.append(p)
        if abs(p[0] - 3.0) < 0.05 + 0.3:  # inside the wall's band: must be in the doorway
            assert 2.5 + 0.3 - 1e-6 <= p[1] <= 3.5 - 0.3 + 1e-6
    assert crowd.phase[0, 0] == DONE
    np.testing.assert_allclose(crowd.positions[0, 0], [5.0, 1.5], atol=0.2)


def test_humans_avoid_each_other():
    grid, obs = room(width=8.0)
    wps = [[[1.0, 2.0], [7.0, 2.05], [7.0, 1.0]], [[7.0, 2.0], [1.0, 1.95], [1.0, 3.0]]]
    crowd = make(grid, obs, wps, [1.0, 1.2])
    gaps = []
    for _ in range(60):
        crowd.step(DT)
        gaps.append(np.linalg.norm(crowd.positions[0, 0] - crowd.positions[0, 1]))
    assert min(gaps) >= 0.6 - 1e-6
    assert crowd.phase[0].tolist()[:2] == [DONE, DONE]


def test_partial_reset_leaves_other_envs_alone():
    grid, obs = room()
    crowd = Crowd(2, 6, CrowdConfig(rest_range_s=(0.0, 0.0)))
    wps = np.array([[[1.0, 1.0], [5.0, 1.0], [5.0, 3.0]]])
    crowd.reset([0, 1], [grid, grid], [obs, obs], [wps, wps], [[1.0], [1.0]], np.random.default_rng(0))
    for _ in range(6):
        crowd.step(DT)
    before = crowd.positions[0].copy(), crowd.phase[0].copy(), crowd.waypoint[0].copy()
    crowd.reset([1], [grid], [obs], [np.array([[[2.0, 2.0], [3.0, 2.0], [4.0, 2.0]]] * 3)], [[0.9, 1.0, 1.1]],
                np.random.default_rng(1))
    np.testing.assert_array_equal(crowd.positions[0], before[0])
    np.testing.assert_array_equal(crowd.phase[0], before[1])
    np.testing.assert_array_equal(crowd.waypoint[0], before[2])
    assert crowd.mask[1].sum() == 3 and crowd.mask[0].sum() == 1
    np.testing.assert_allclose(crowd.positions[1, :3], [[2.0, 2.0]] * 3)


def test_batched_step_equals_separate_crowds():
    scenes = [room(), room(wall_x=3.0), room(width=8.0)]
    wps = [np.array([[[1.0, 1.0], [4.5, 3.0], [1.0, 3.0]], [[4.5, 3.0], [1.0, 1.0], [5.0, 1.0]]]),
           np.array([[[1.0, 0.8], [5.0, 0.8], [5.0, 3.0]]]),
           np.array([[[1.0, 2.0], [7.0, 2.0], [1.0, 1.0]], [[7.0, 2.0], [1.0, 2.0], [7.0, 3.0]], [[4.0, 1.0], [4.0, 3.0], [2.0, 2.0]]])]
    speeds = [[1.0, 0.9], [1.1], [0.8, 1.2, 1.0]]
    cfg = CrowdConfig(rest_range_s=(0.0, 1.0))
    batched = Crowd(3, 6, cfg)
    batched.reset([0, 1, 2], [s[0] for s in scenes], [s[1] for s in scenes], wps, speeds, np.random.default_rng(5))
    singles = []
    for e in range(3):
        c = Crowd(1, 6, cfg)
        c.reset([0], [scenes[e][0]], [scenes[e][1]], [wps[e]], [speeds[e]], np.random.default_rng(5))
        c.rest[0] = batched.rest[e]
        c.rest_left[0] = batched.rest_left[e]
        singles.append(c)
    for _ in range(40):
        batched.step(DT)
        for c in singles:
            c.step(DT)
    for e, c in enumerate(singles):
        np.testing.assert_array_equal(batched.positions[e], c.positions[0])
        np.testing.assert_array_equal(batched.futures(5)[e], c.futures(5)[0])


@pytest.mark.parametrize("avoid", [False, True])
def test_robot_avoidance_flag(avoid):
    grid, obs = room(width=8.0)
    crowd = make(grid, obs, [[[1.0, 2.0], [7.0, 2.0], [7.0, 3.0]]], [1.0],
                 CrowdConfig(rest_range_s=(0.0, 0.0), avoid_robot=avoid))
    robot = np.array([[4.0, 2.08]])  # standing (nearly) on the human's path
    gaps = []
    for _ in range(40):
        crowd.step(DT, robot_pos=robot)
        gaps.append(np.linalg.norm(crowd.positions[0, 0] - robot[0]))
    if avoid:
        assert min(gaps) >= 0.3 + 0.25 - 1e-6
        assert crowd.positions[0, 0, 0] > 5.0  # and still got past
    else:
        assert min(gaps) < 0.1  # walks straight through a robot it ignores


def test_bad_input_raises_clear_errors():
    grid, obs = room()
    with pytest.raises(FalconInputError, match="max 6"):
        make(grid, obs, np.zeros((7, 3, 2)) + 1.0, [1.0] * 7)
    with pytest.raises(FalconInputError, match="speeds"):
        make(grid, obs, [[[1.0, 1.0], [2.0, 1.0], [3.0, 1.0]]], [0.0])
    with pytest.raises(FalconInputError, match="rest_range_s"):
        CrowdConfig(rest_range_s=(2.0, 1.0))
    with pytest.raises(FalconInputError, match="env ids"):
        Crowd(2, 6).reset([2], [grid], [obs], [np.zeros((0, 3, 2))], [np.zeros(0)], np.random.default_rng(0))


def test_crowd_png_command(tmp_path):
    from falcon.cli.data import main

    out = tmp_path / "crowd.png"
    assert main(["crowd-png", "--family", "home", "--seed", "0", "--steps", "12", "--out", str(out)]) == 0
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary file left behind
    assert main(["crowd-png", "--out", str(tmp_path / "crowd.jpg")]) == 2

"""The A* baseline: grid A* paths on the eroded map, the follower's actions, and its human-free success."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from eval_world import env_config, make_episodes, make_test_env, make_world
from tensordict import TensorDict

from falcon import keys
from falcon.baselines.astar import AStarConfig, AStarPolicy
from falcon.baselines.planner import PlannerConfig, WaypointPlanner
from falcon.baselines.policy import OracleWorld
from falcon.sim.navigation.navgrid import NavGrid
from falcon.sim.robot import FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from falcon.errors import FalconInputError
from falcon.evaluation.runner import evaluate


def two_rooms() -> NavGrid:
    """8 m x 4 m, a wall at x = 4 m with a 1 m door at y in [0.5, 1.5] (0.05 m cells)."""
    free = np.ones((80, 160), bool)
    free[:, 79:81] = False
    free[10:30, 79:81] = True
    return NavGrid.from_free_mask(free, origin=(0.0, 0.0), cell=0.05, robot_radius=0.25)


def obs_td(pose, goal, geodesic, init=True, scene=0) -> TensorDict:
    b = len(pose)
    return TensorDict({
        keys.ROBOT_POSE: torch.tensor(pose, dtype=torch.float32),
        keys.GOAL_WORLD: torch.tensor(goal, dtype=torch.float32),
        keys.SCENE_INDEX: torch.full((b, 1), scene, dtype=torch.int64),
        keys.GEODESIC_TO_GOAL: torch.tensor(geodesic, dtype=torch.float32).reshape(b, 1),
        keys.IS_INIT: torch.full((b, 1), init),
    }, batch_size=[b])


def test_path_goes_through_the_door_on_navigable_cells_close_to_the_geodesic():
    grid = two_rooms()
    planner = WaypointPlanner([grid])
    start, goal = np.array([1.0, 3.0]), np.array([7.0, 3.0])
    path = planner.shortest_path(start, goal, 0)
    assert np.allclose(path[0], start) and np.allclose(path[-1], goal)
    assert all(grid.segment_is_navigable(a, b) for a, b in zip(path[:-1], path[1:]))
    # Where the path crosses the wall's line x = 4 m: inside the door.
    crossing = [a[1] + (4.0 - a[0]) / (b[0] - a[0]) * (b[1] - a[1]) for a, b in zip(path[:-1], path[1:])
                if (a[0] - 4.0) * (b[0] - 4.0) < 0]
    assert len(crossing) == 1 and 0.5 < crossing[0] < 1.5
    geodesic = float(grid.geodesic_distance(grid.geodesic_field(goal), start))
    # The clearance cost may lengthen the path a little, never much.
    assert geodesic <= grid.path_length(path) <= 1.05 * geodesic


def test_path_keeps_the_margin_off_walls_where_there_is_room():
    grid = two_rooms()
    path = WaypointPlanner([grid], PlannerConfig(clearance_margin=0.15)).shortest_path(
        np.array([1.0, 2.0]), np.array([3.5, 0.6]), 0)
    samples = np.concatenate([a + np.linspace(0, 1, 50)[:, None] * (b - a) for a, b in zip(path[:-1], path[1:])])
    inner = samples[5:-5]  # away from the (low-clearance) end points
    clearance = grid.clearance[tuple(grid.world_to_cell(inner).T)]
    assert clearance.min() >= 0.25 + 0.15 - 0.05


def test_planner_replans_when_the_robot_is_pushed_off_its_path():
    grid = two_rooms()
    planner = WaypointPlanner([grid])
    goal = np.array([[7.0, 3.0]])
    start = np.array([[1.0, 3.0]])
    target, _ = planner.next_waypoints(start, goal, np.array([0]))
    assert planner.num_replans == 1
    ahead = start + 0.25 * (target - start) / np.linalg.norm(target - start)
    target, _ = planner.next_waypoints(ahead, goal, np.array([0]))  # one step along the path
    assert planner.num_replans == 1
    # Shoved through the wall: the waypoint (by the door) is out of sight, so it plans afresh from here.
    shoved = np.array([[4.6, 3.8]])
    target, final = planner.next_waypoints(shoved, goal, np.array([0]))
    assert planner.num_replans == 2
    assert final[0] and np.allclose(target, goal)  # from there the goal is in plain sight


def test_follower_turns_toward_the_waypoint_then_steps_and_stops_only_within_success_distance():
    world = OracleWorld(navgrids=[two_rooms()], obstacle_sets=None)
    policy = AStarPolicy(world)
    goal = [[3.0, 3.0]] * 4
    poses = [[1.0, 3.0, 0.0], [1.0, 3.0, math.pi / 2], [1.0, 3.0, -math.pi / 2], [2.9, 3.0, 0.0]]
    action = policy(obs_td(poses, goal, [2.0, 2.0, 2.0, 0.1]))[keys.ACTION].tolist()
    assert action == [FORWARD, TURN_RIGHT, TURN_LEFT, STOP]
    # 0.21 m away (geodesic) is not within the 0.2 m success distance: no STOP.
    action = policy(obs_td([[2.79, 3.0, 0.0]], [[3.0, 3.0]], [0.21]))[keys.ACTION].tolist()
    assert action == [FORWARD]


def test_a_stop_margin_moves_the_stop_inside_the_success_distance():
    world = OracleWorld(navgrids=[two_rooms()], obstacle_sets=None)
    poses, goal, geodesic = [[2.85, 3.0, 0.0], [2.9, 3.0, 0.0]], [[3.0, 3.0]] * 2, [0.15, 0.1]
    assert AStarPolicy(world)(obs_td(poses, goal, geodesic))[keys.ACTION].tolist() == [STOP, STOP]
    margin = AStarPolicy(world, AStarConfig(stop_margin=0.07))  # STOP below 0.13 m
    assert margin(obs_td(poses, goal, geodesic))[keys.ACTION].tolist() == [FORWARD, STOP]


def test_the_baseline_reads_no_observation_and_no_human():
    policy = AStarPolicy(OracleWorld(navgrids=[two_rooms()], obstacle_sets=None))
    read = set(policy.in_keys)
    assert not read & set(keys.OBSERVATION_KEYS)
    assert not read & {keys.HUMAN_POS, keys.HUMAN_POS_WORLD, keys.HUMAN_VEL_WORLD, keys.HUMAN_MASK}
    assert policy.out_keys == [keys.ACTION]


def test_bad_settings_fail_at_construction():
    with pytest.raises(FalconInputError, match="heading_tolerance_deg"):
        AStarConfig(heading_tolerance_deg=0.0)
    with pytest.raises(FalconInputError, match="waypoint_radius"):
        PlannerConfig(waypoint_radius=-1.0)
    with pytest.raises(FalconInputError, match="stop_margin.*>= 0 metres"):
        AStarConfig(stop_margin=-0.1)
    with pytest.raises(FalconInputError, match=r"stop_margin.*below the success distance \(0\.2 m\)"):
        AStarPolicy(OracleWorld(navgrids=[two_rooms()], obstacle_sets=None), AStarConfig(stop_margin=0.2))


def test_a_bearing_exactly_between_two_headings_is_met_instead_of_swinging():
    """A goal at 45 deg with 10 deg turns from yaw 0: the float32 yaws after 4 and 5 turns are both ~5 deg off it."""
    policy = AStarPolicy(OracleWorld(navgrids=[two_rooms()], obstacle_sets=None, turn_angle_deg=10.0))
    turn = math.radians(10.0)
    yaws = torch.cumsum(torch.full((5,), turn, dtype=torch.float32), 0)[3:].tolist()  # (as the env sums them)
    goal = [[2.5, 2.5]] * 2
    action = policy(obs_td([[1.0, 1.0, y] for y in yaws], goal, [2.1, 2.1]))[keys.ACTION].tolist()
    assert action == [FORWARD, FORWARD]


def test_astar_succeeds_in_human_free_episodes():
    """The issue's check: >= 95% success on a small generated set without humans."""
    episodes = make_episodes(32, seed=0, humans=False)
    env = make_test_env(make_world(episodes), env_config(num_envs=8, humans=False, resolution=8), seed=0)
    records = evaluate(env, AStarPolicy.from_env(env), progress=False).records
    assert len(records) == 32
    success = np.mean([r["success"] for r in records])
    assert success >= 0.95, [r["end"] for r in records]
    assert np.mean([r["spl"] for r in records]) > 0.85  # near-shortest paths

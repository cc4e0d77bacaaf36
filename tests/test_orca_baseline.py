"""The ORCA baseline: a true ORCA velocity among oracle humans, realised with the discrete actions."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from eval_world import env_config, make_episodes, make_test_env, make_world
from tensordict import TensorDict

from falcon import keys
from falcon.baselines.astar import AStarPolicy
from falcon.baselines.orca_policy import OrcaPolicy, OrcaPolicyConfig
from falcon.baselines.policy import OracleWorld
from falcon.sim.navigation.navgrid import NavGrid
from falcon.sim.crowd.obstacles import ObstacleSet, obstacles_from_grid
from falcon.sim.robot import FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from falcon.errors import FalconInputError
from falcon.evaluation.runner import evaluate


def open_room() -> OracleWorld:
    free = np.ones((120, 200), bool)  # 10 m x 6 m
    grid = NavGrid.from_free_mask(free, origin=(0.0, 0.0), cell=0.05, robot_radius=0.25)
    return OracleWorld(navgrids=[grid], obstacle_sets=[ObstacleSet.from_polygons(
        obstacles_from_grid(grid.free, grid.origin, grid.cell))])


def td(pose, goal, humans=(), human_vel=(), m=6, geodesic=None) -> TensorDict:
    pos, vel, mask = np.zeros((1, m, 2)), np.zeros((1, m, 2)), np.zeros((1, m), bool)
    for k, (p, v) in enumerate(zip(humans, human_vel)):
        pos[0, k], vel[0, k], mask[0, k] = p, v, True
    d = np.linalg.norm(np.subtract(goal, pose[:2])) if geodesic is None else geodesic
    return TensorDict({
        keys.ROBOT_POSE: torch.tensor([pose], dtype=torch.float32),
        keys.GOAL_WORLD: torch.tensor([goal], dtype=torch.float32),
        keys.SCENE_INDEX: torch.zeros(1, 1, dtype=torch.int64),
        keys.GEODESIC_TO_GOAL: torch.tensor([[d]], dtype=torch.float32),
        keys.HUMAN_POS_WORLD: torch.tensor(pos, dtype=torch.float32),
        keys.HUMAN_VEL_WORLD: torch.tensor(vel, dtype=torch.float32),
        keys.HUMAN_MASK: torch.tensor(mask),
        keys.IS_INIT: torch.ones(1, 1, dtype=torch.bool),
    }, batch_size=[1])


def test_free_space_velocity_is_the_preferred_one_and_the_robot_walks_straight():
    policy = OrcaPolicy(open_room())
    assert policy(td([2.0, 3.0, 0.0], [8.0, 3.0]))[keys.ACTION].item() == FORWARD
    xy = np.array([[2.0, 3.0]])
    pref = policy.preferred_velocity(xy, np.array([[8.0, 3.0]]))
    obs = {"human_pos": np.zeros((1, 6, 2)), "human_vel": np.zeros((1, 6, 2)), "human_mask": np.zeros((1, 6), bool),
           "scene": np.zeros(1, np.int64)}
    assert np.allclose(policy.orca_velocity(obs, xy, pref), [[1.0, 0.0]], atol=1e-9)
    # Facing away, it turns (never STOP away from the goal).
    assert policy(td([2.0, 3.0, math.pi / 2], [8.0, 3.0]))[keys.ACTION].item() == TURN_RIGHT
    assert policy(td([7.9, 3.0, 0.0], [8.0, 3.0], geodesic=0.1))[keys.ACTION].item() == STOP


def test_an_oncoming_human_bends_the_velocity_and_the_robot_gives_way():
    policy = OrcaPolicy(open_room())
    xy = np.array([[2.0, 3.0]])
    pref = policy.preferred_velocity(xy, np.array([[8.0, 3.0]]))
    obs = {"human_pos": np.array([[[3.2, 3.05]] + [[0.0, 0.0]] * 5]),
           "human_vel": np.array([[[-1.0, 0.0]] + [[0.0, 0.0]] * 5]),
           "human_mask": np.array([[True] + [False] * 5]), "scene": np.zeros(1, np.int64)}
    v = policy.orca_velocity(obs, xy, pref)[0]
    assert np.linalg.norm(v - pref[0]) > 0.3  # not straight on into the human
    # Walking head-on into a human 1.2 m ahead is not what it does: it turns away or waits.
    action = policy(td([2.0, 3.0, 0.0], [8.0, 3.0], humans=[[3.2, 3.05]], human_vel=[[-1.0, 0.0]]))[keys.ACTION].item()
    assert action in (TURN_LEFT, TURN_RIGHT)


def test_reads_oracle_humans_but_no_observation():
    policy = OrcaPolicy(open_room())
    assert {keys.HUMAN_POS_WORLD, keys.HUMAN_VEL_WORLD, keys.HUMAN_MASK} <= set(policy.in_keys)
    assert not set(policy.in_keys) & set(keys.OBSERVATION_KEYS)


def test_bad_settings_fail_at_construction():
    with pytest.raises(FalconInputError, match="max_speed"):
        OrcaPolicyConfig(max_speed=0.0)
    with pytest.raises(FalconInputError, match="wait_speed_fraction"):
        OrcaPolicyConfig(wait_speed_fraction=1.5)


def test_orca_reaches_human_free_goals():
    episodes = make_episodes(16, seed=0, humans=False)
    env = make_test_env(make_world(episodes), env_config(num_envs=8, humans=False, resolution=8), seed=0)
    records = evaluate(env, OrcaPolicy.from_env(env), progress=False).records
    assert np.mean([r["success"] for r in records]) >= 0.9


def test_orca_collides_with_humans_less_often_than_astar():
    """The issue's check (the paper's ordering), on the same 96 episodes with humans, same crowd seed."""
    episodes = make_episodes(96, seed=1, humans=True)
    env = make_test_env(make_world(episodes), env_config(num_envs=16, humans=True, resolution=8), seed=0)
    scores = {}
    for name, cls in (("astar", AStarPolicy), ("orca", OrcaPolicy)):
        env.set_seed(0)  # the same episodes in the same order with the same crowd randomness
        records = evaluate(env, cls.from_env(env), progress=False).records
        assert len(records) == 96
        scores[name] = {m: float(np.mean([r[m] for r in records])) for m in ("h_coll", "success", "psc")}
    assert scores["orca"]["h_coll"] < scores["astar"]["h_coll"] - 0.05, scores
    assert scores["orca"]["success"] > 0.2, scores  # it avoids by moving on, not by giving up

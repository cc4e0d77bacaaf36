"""Velocity control (env.action=velocity): unicycle motion with sliding, clipping, the STOP rule, env and gym specs.

Motion is checked against analytic geometry on open grids (a straight run, a
turn in place, the exact unicycle arc); the STOP rule and the env in the empty
walled room with hand-made episodes (``env_fixtures.room_world``); specs and
random rollouts on the tiny built-in dataset.
"""

from __future__ import annotations

import math

import gymnasium
import numpy as np
import pytest
import torch
from env_fixtures import TINY_EXTRA, episode, room_config, room_world, tiny_config
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env
from torchrl.data import Bounded
from torchrl.envs.utils import check_env_specs

import falcon.envs  # noqa: F401  (registers falcon/SocialNav-v0)
from falcon import keys
from falcon.envs.gym_env import ENV_ID
from falcon.envs.make_env import make_base_env, make_env
from falcon.errors import FalconInputError
from falcon.sim.config import SimConfig
from falcon.sim.navigation.navgrid import NavGrid
from falcon.sim.robot import RobotConfig, RobotMotion

CELL = 0.05
CFG = RobotConfig()
V_MAX = 1.0  # m/s, SimConfig's default max_linear_speed
W_MAX = math.radians(10.0) / 0.25  # rad/s, the discrete turn rate: SimConfig's default angular bound


def room_grid(w=4.0, h=4.0) -> NavGrid:
    """An empty w x h m room: the grid border is the wall; navigable is 0.25 m inside it."""
    return NavGrid.from_free_mask(np.ones((round(h / CELL), round(w / CELL)), bool), (0.0, 0.0), CELL, 0.25)


def drive(grid, pose, v, w, cfg=CFG):
    poses, slid = RobotMotion([grid], cfg).step_velocity(np.array([pose], float), np.array([[v, w]], float), np.array([0]))
    return poses[0], bool(slid[0])


def _wrap(a):
    return math.remainder(a, 2 * math.pi)


# --- motion ---------------------------------------------------------------------------
def test_default_bounds_are_the_discrete_speeds():
    low, high = SimConfig().validate().velocity_bounds()
    np.testing.assert_allclose(low, [0.0, -W_MAX])
    np.testing.assert_allclose(high, [V_MAX, W_MAX])
    low, high = SimConfig(max_linear_speed=0.5, max_angular_speed=2.0).validate().velocity_bounds()
    assert low.tolist() == [0.0, -2.0] and high.tolist() == [0.5, 2.0]
    # None resolves to the robot's own turn rate
    assert SimConfig().velocity_bounds(RobotConfig(turn_angle_deg=30.0))[1][1] == pytest.approx(math.radians(30) / 0.25)


@pytest.mark.parametrize("yaw", np.linspace(-math.pi, math.pi, 9)[:-1])
def test_full_speed_straight_moves_v_dt_along_the_heading(yaw):
    p, slid = drive(room_grid(), (2.0, 2.0, yaw), V_MAX, 0.0)
    np.testing.assert_allclose(p[:2], [2.0 + 0.25 * math.cos(yaw), 2.0 + 0.25 * math.sin(yaw)], atol=1e-12)
    assert p[2] == pytest.approx(yaw) and not slid


@pytest.mark.parametrize("w", [W_MAX, -W_MAX, 3.0])
def test_turn_in_place_turns_omega_dt(w):
    p, slid = drive(room_grid(), (2.0, 2.0, 3.0), 0.0, w)
    assert p[:2].tolist() == [2.0, 2.0] and not slid
    assert p[2] == pytest.approx(_wrap(3.0 + w * 0.25), abs=1e-12)
    assert -math.pi <= p[2] < math.pi


@pytest.mark.parametrize("v, w", [(1.0, W_MAX), (1.0, -W_MAX), (0.6, 0.3), (1.0, 4.0), (0.3, -6.0)])
def test_arc_ends_on_the_exact_unicycle_arc(v, w):
    yaw0, dt = 0.4, CFG.dt
    p, slid = drive(room_grid(), (2.0, 2.0, yaw0), v, w)
    r = v / w
    exact = np.array([2.0 + r * (math.sin(yaw0 + w * dt) - math.sin(yaw0)),
                      2.0 - r * (math.cos(yaw0 + w * dt) - math.cos(yaw0))])
    # The midpoint rule walks the arc's chords: each sub-step's direction is its chord's exactly and its length
    # v·h exceeds the chord 2r·sin(φ/2) by at most r·φ³/24 (φ = ω·dt/n), so n sub-steps end within v·dt·φ²/24.
    n = math.ceil(v * dt / CFG.substep - 1e-9)
    phi = w * dt / n
    bound = v * dt * phi**2 / 24
    err = np.linalg.norm(p[:2] - exact)
    assert err <= bound * 1.001 + 1e-12
    assert err >= 0.5 * bound  # the bound is tight: the check would see a wrong heading or sub-step count
    assert p[2] == pytest.approx(_wrap(yaw0 + w * dt), abs=1e-12) and not slid


def test_motion_refuses_reversing_and_non_finite_commands():
    motion = RobotMotion([room_grid()], CFG)
    for bad in ([-0.1, 0.0], [np.inf, 0.0], [0.5, np.nan]):
        with pytest.raises(ValueError, match="velocity|v must"):
            motion.step_velocity(np.array([[2.0, 2.0, 0.0]]), np.array([bad]), np.array([0]))


# --- sliding --------------------------------------------------------------------------
def _nav_edge_y(grid):
    """Largest navigable cell-centre y in the room's middle column."""
    rows = np.flatnonzero(grid.navigable[:, grid.shape[1] // 2])
    return grid.cell_to_world(np.array([rows[-1], grid.shape[1] // 2]))[1]


@pytest.mark.parametrize("angle_deg", [30, 60])
@pytest.mark.parametrize("w", [0.0, 0.2])
def test_driving_into_a_wall_at_an_angle_slides_along_it(angle_deg, w):
    g = room_grid()
    y_edge = _nav_edge_y(g)
    pose = np.array([1.0, y_edge, math.radians(angle_deg)])
    for _ in range(3):
        new, slid = drive(g, pose, V_MAX, w)
        assert slid and g.is_navigable(new[:2])
        assert abs(new[1] - y_edge) <= CELL
        # the tangential part of the move (its heading turning by up to ω·dt) is kept
        along = 0.25 * math.cos(pose[2] + w * 0.125)
        assert new[0] - pose[0] == pytest.approx(along, abs=0.02)
        pose = new


def test_head_on_into_a_wall_stops_at_it():
    g = room_grid()
    y_edge = _nav_edge_y(g)
    p, slid = drive(g, (2.0, y_edge - 0.1, math.pi / 2), V_MAX, 0.0)
    assert slid and g.is_navigable(p[:2]) and p[0] == pytest.approx(2.0)
    assert y_edge - CELL / 2 <= p[1] <= y_edge + CELL / 2
    again, slid = drive(g, p, V_MAX, 0.0)
    assert slid and np.allclose(again[:2], p[:2], atol=CELL)


def test_random_velocity_walks_never_leave_their_island():
    rng = np.random.default_rng(0)
    free = np.ones((80, 80), bool)
    for _ in range(10):
        y, x = rng.integers(0, 80, 2)
        free[y : y + rng.integers(2, 20), x : x + rng.integers(2, 20)] = False
    g = NavGrid.from_free_mask(free, (-1.0, 2.0), CELL, 0.25)
    b = 24
    poses = np.concatenate([g.sample_navigable(rng, b, island=g.largest_island()), rng.uniform(-3, 3, (b, 1))], 1)
    motion = RobotMotion([g], CFG)
    n_slid = 0
    for _ in range(150):
        cmd = np.stack([rng.uniform(0, V_MAX, b), rng.uniform(-W_MAX, W_MAX, b)], 1)
        new, slid = motion.step_velocity(poses, cmd, np.zeros(b, int))
        assert g.is_navigable(new[:, :2]).all()
        assert (g.island_of(new[:, :2]) == g.island_of(poses[:, :2])).all()
        assert np.all(np.linalg.norm(new[:, :2] - poses[:, :2], axis=1) <= cmd[:, 0] * CFG.dt + 1e-9)
        n_slid += slid.sum()
        poses = new
    assert n_slid > 20  # the walks did hit walls


# --- simulator: clipping, prev_action, the STOP rule, STL ----------------------------------
def _env(start, goal, yaw=0.0, **cfg):
    return make_base_env(room_config(action="velocity", **cfg), world=room_world([episode(start, goal, yaw=yaw)]))


def _step(env, td, v, w):
    td = td.clone()
    td[keys.ACTION] = torch.tensor([[v, w]], dtype=torch.float32)
    return env.step(td)["next"]


def test_commands_are_clipped_and_prev_action_holds_the_clipped_one():
    env = _env((2.0, 3.0), (6.0, 3.0))
    td = env.reset()
    assert td[keys.PREV_ACTION].tolist() == [[0.0, 0.0]]
    out = _step(env, td, 5.0, 10.0)
    high = env.sim.velocity_high
    np.testing.assert_allclose(out[keys.PREV_ACTION].numpy(), [high], rtol=1e-6)
    ref, _ = drive(env.navgrids[0], (2.0, 3.0, 0.0), *high)
    np.testing.assert_allclose(env.sim.pose[0], ref, atol=1e-12)  # as if [v_max, ω_max] had been asked
    out = _step(env, out, -1.0, -10.0)  # reversing is clipped to standing still
    assert out[keys.PREV_ACTION].numpy()[0] == pytest.approx([0.0, -high[1]])
    np.testing.assert_allclose(env.sim.pose[0, :2], ref[:2], atol=1e-12)
    env.sim.reset()
    assert env.sim.prev_action.tolist() == [[0.0, 0.0]]


def test_a_non_finite_command_is_refused():
    env = _env((2.0, 3.0), (6.0, 3.0))
    env.reset()
    with pytest.raises(FalconInputError, match="action"):
        env.sim.step(np.array([[np.nan, 0.0]]))
    with pytest.raises(FalconInputError, match="action"):
        env.sim.step(np.array([0.5, 0.0]))  # (B,) not (B, 2)


@pytest.mark.parametrize("goal_x, v, ends", [(2.1, 0.05, True), (2.6, 0.05, False), (2.1, 0.15, False)],
                         ids=["slow-inside", "slow-outside", "fast-inside"])
def test_stop_is_slow_driving_inside_the_success_radius(goal_x, v, ends):
    env = _env((2.0, 3.0), (goal_x, 3.0))
    out = _step(env, env.reset(), v, 0.0)
    assert out["terminated"].item() is ends and out["done"].item() is ends and not out["truncated"].item()
    assert out[keys.SUCCESS].item() is ends
    assert out[keys.EPISODE_METRICS, "success"].item() == float(ends)


def test_stop_reads_the_distance_after_the_step():
    # 0.55 m from the goal before the step, 0.4375 m after (v = 0.45 m/s for 0.25 s), inside 0.5 m
    env = _env((2.0, 3.0), (2.55, 3.0), success_distance=0.5, stop_speed=0.5)
    td = env.reset()
    assert td[keys.GEODESIC_TO_GOAL].item() > 0.5
    out = _step(env, td, 0.45, 0.0)
    assert out[keys.GEODESIC_TO_GOAL].item() < 0.5
    assert out[keys.SUCCESS].item() and out["terminated"].item()


def test_stl_uses_the_max_linear_speed():
    env = _env((1.0, 3.0), (4.0, 3.0), max_linear_speed=0.5)
    td = env.reset()
    for _ in range(24):  # 3 m at 0.5 m/s: 24 steps of 0.125 m
        td = _step(env, td, 0.5, 0.0)
        assert not td["done"].item()
    td = _step(env, td, 0.0, 0.0)
    m = td[keys.EPISODE_METRICS]
    assert m["success"].item() == 1.0 and m["path_length"].item() == pytest.approx(3.0, abs=1e-5)
    geo = env.sim.metrics.shortest_path[0]
    assert m["stl"].item() == pytest.approx((geo / 0.5) / (25 * 0.25), abs=1e-5)  # T* = ℓ*/0.5 m/s, T = 25 dt


# --- the TorchRL env ------------------------------------------------------------------------
@pytest.mark.parametrize("with_rewards", [False, True], ids=["base", "reward-stack"])
def test_env_specs_are_the_bounded_velocity_box(tiny_world, tiny_data_dir, with_rewards):
    cfg = tiny_config(tiny_data_dir, num_envs=2, action="velocity", max_angular_speed=1.5)
    env = make_env(cfg, world=tiny_world) if with_rewards else make_base_env(cfg, world=tiny_world)
    base = env.base_env if with_rewards else env
    low, high = cfg.velocity_bounds()
    for spec in (base.action_spec, base.observation_spec[keys.PREV_ACTION]):
        assert isinstance(spec, Bounded) and spec.shape == (2, 2) and spec.dtype == torch.float32
        np.testing.assert_array_equal(spec.space.low.numpy(), np.tile(low.astype(np.float32), (2, 1)))
        np.testing.assert_array_equal(spec.space.high.numpy(), np.tile(high.astype(np.float32), (2, 1)))
    check_env_specs(env, seed=0)
    td = env.rollout(6, break_when_any_done=False)  # random actions from the spec
    action = td[keys.ACTION]
    assert action.shape == (2, 6, 2) and action.dtype == torch.float32
    assert env.action_spec.is_in(env.rand_action()[keys.ACTION])
    # prev_action is the previous command (in bounds, so unclipped), zeros at the start
    assert (td[keys.PREV_ACTION][:, 0] == 0).all()
    ended = td["next", "done"][..., 0]
    np.testing.assert_array_equal(td["next", keys.PREV_ACTION][~ended].numpy(), action[~ended].numpy())


# --- gymnasium ------------------------------------------------------------------------------
def _gym(world, data_dir, **kw):
    options = dict(split="val", data_dir=str(data_dir), extra=dict(TINY_EXTRA), renderer_threads=1,
                   action="velocity", sensors=["lidar"], lidar_beams=32)
    options.update(kw)
    return gymnasium.make(ENV_ID, world=world, **options)


def test_gym_spaces_are_boxes_and_a_sampled_action_steps(tiny_world, tiny_data_dir):
    env = _gym(tiny_world, tiny_data_dir)
    low, high = SimConfig().velocity_bounds()
    for space in (env.action_space, env.observation_space["prev_action"]):
        assert isinstance(space, spaces.Box) and space.shape == (2,) and space.dtype == np.float32
        np.testing.assert_array_equal(space.low, low.astype(np.float32))
        np.testing.assert_array_equal(space.high, high.astype(np.float32))
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs["prev_action"].tolist() == [0.0, 0.0] and set(obs) == {"lidar", "pointgoal", "prev_action"}
    env.action_space.seed(0)
    action = env.action_space.sample()
    obs, reward, terminated, truncated, info = env.step(action)
    assert env.observation_space.contains(obs) and np.isfinite(reward)
    np.testing.assert_array_equal(obs["prev_action"], action)
    env.close()


@pytest.mark.parametrize("action", [[1.5, 0.0], [0.5, -1.0], [-0.1, 0.0], [0.5], [np.nan, 0.0], "fast", 2],
                         ids=["v-high", "w-low", "v-negative", "shape", "nan", "text", "discrete"])
def test_gym_refuses_an_action_outside_the_box(tiny_world, tiny_data_dir, action):
    env = _gym(tiny_world, tiny_data_dir)
    env.reset(seed=0)
    with pytest.raises(FalconInputError, match=r"field 'action'.*low \[0\.0, -0\.69.*high \[1\.0, 0\.69"):
        env.step(action)
    env.close()


# --- config -------------------------------------------------------------------------------------
@pytest.mark.parametrize("key, value", [
    ("action", "wheels"), ("action", None),
    ("max_linear_speed", 0.0), ("max_linear_speed", -1.0), ("max_linear_speed", math.inf), ("max_linear_speed", "1"),
    ("max_angular_speed", 0.0), ("max_angular_speed", math.nan), ("max_angular_speed", True),
    ("stop_speed", 0.0), ("stop_speed", 1.0), ("stop_speed", 2.0), ("stop_speed", None),
])
def test_bad_velocity_config_names_the_key(key, value):
    with pytest.raises(FalconInputError, match=rf"field 'env\.{key}'") as err:
        SimConfig(**{key: value}).validate()
    assert err.value.field == f"env.{key}" and repr(value) in str(err.value) and "accepted" in str(err.value)

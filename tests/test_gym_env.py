"""The gymnasium view of the simulator: registration, env_checker, observation vs info, reward, errors."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from env_fixtures import TINY_EXTRA
from gymnasium.utils.env_checker import check_env

import falcon.envs  # noqa: F401  (registers falcon/SocialNav-v0)
from falcon.envs.gym_env import ENV_ID, SocialNavGymEnv
from falcon.sim.robot import STOP, TURN_LEFT
from falcon.errors import FalconInputError


def _make(world, data_dir, **kw):
    options = dict(split="val", data_dir=str(data_dir), extra=dict(TINY_EXTRA), resolution=16, renderer_threads=1)
    options.update(kw)
    return gymnasium.make(ENV_ID, world=world, **options)


def test_registered_and_passes_the_env_checker(tiny_world, tiny_data_dir):
    env = _make(tiny_world, tiny_data_dir)
    assert isinstance(env.unwrapped, SocialNavGymEnv)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker warns about doubtful spaces; none here
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_observation_holds_policy_inputs_only_and_info_the_privileged_state(tiny_world, tiny_data_dir):
    env = _make(tiny_world, tiny_data_dir)
    obs, info = env.reset(seed=0)
    assert set(obs) == {"depth", "pointgoal", "prev_action"}
    assert obs["depth"].shape == (1, 16, 16) and obs["depth"].dtype == np.float32
    assert env.observation_space.contains(obs)
    priv = info["privileged"]
    assert not set(priv) & set(obs)
    n = priv["human_count"]
    assert n == tiny_world.episodes[env.unwrapped.sim.episode_index[0]].human_num > 0
    assert priv["human_mask"].sum() == n and priv["human_pos"].shape == (6, 2)
    assert priv["human_future"].shape == (6, 5, 2)
    # human_pos is human_pos_world in the robot frame
    x, y, yaw = priv["robot_pose"]
    rel = priv["human_pos_world"][:n] - [x, y]
    rot = np.stack([np.cos(yaw) * rel[:, 0] + np.sin(yaw) * rel[:, 1], -np.sin(yaw) * rel[:, 0] + np.cos(yaw) * rel[:, 1]], -1)
    np.testing.assert_allclose(priv["human_pos"][:n], rot, atol=1e-9)
    # pointgoal from the privileged pose and goal
    g = priv["goal_world"] - [x, y]
    assert obs["pointgoal"][0] == pytest.approx(np.hypot(*g), abs=1e-5)
    assert priv["episode_id"] == tiny_world.episodes[env.unwrapped.sim.episode_index[0]].episode_id
    assert "episode_metrics" not in info
    env.close()


def test_reward_is_pointnav_and_metrics_come_at_the_end(tiny_world, tiny_data_dir):
    env = _make(tiny_world, tiny_data_dir)
    _, info = env.reset(seed=3)
    geo = info["privileged"]["geodesic_to_goal"]
    _, reward, terminated, truncated, info = env.step(TURN_LEFT)
    new_geo = info["privileged"]["geodesic_to_goal"]
    assert reward == pytest.approx(-1.5 * (new_geo - geo) - 0.002)
    if not terminated:  # a human can walk into the robot on the first step
        _, reward, terminated, truncated, info = env.step(STOP)
    assert terminated and not truncated
    m = info["episode_metrics"]
    assert set(m) >= {"success", "spl", "stl", "psc", "h_coll", "path_length", "num_steps"}
    if m["success"]:
        assert reward == pytest.approx(10.0 - 0.002, abs=0.5)
    env.close()


def test_same_seed_same_episode(tiny_world, tiny_data_dir):
    a, b = _make(tiny_world, tiny_data_dir), _make(tiny_world, tiny_data_dir)
    obs_a, _ = a.reset(seed=11)
    obs_b, _ = b.reset(seed=11)
    for _ in range(5):
        np.testing.assert_array_equal(obs_a["depth"], obs_b["depth"])
        obs_a = a.step(1)[0]
        obs_b = b.step(1)[0]
    a.close()
    b.close()


@pytest.mark.parametrize("kwargs, field", [({"num_envs": 2}, "num_envs"), ({"colour": "red"}, "colour"),
                                           ({"split": "dev"}, "env.split")])
def test_bad_options_are_one_clear_error(tiny_world, tiny_data_dir, kwargs, field):
    with pytest.raises(FalconInputError, match=field):
        _make(tiny_world, tiny_data_dir, **kwargs)


def test_bad_action_is_one_clear_error(tiny_world, tiny_data_dir):
    env = SocialNavGymEnv(world=tiny_world, split="val", resolution=16, renderer_threads=1)
    env.reset(seed=0)
    with pytest.raises(FalconInputError, match="action"):
        env.step(7)
    env.close()

"""``step()`` (or ``reset()``) after ``close()`` is one clear error, for the TorchRL and the gymnasium env."""

from __future__ import annotations

import gymnasium
import pytest
import torch
from env_fixtures import TINY_EXTRA, tiny_config

from falcon import keys
from falcon.envs.gym_env import ENV_ID
from falcon.envs.make_env import make_base_env, make_env
from falcon.sim.robot import TURN_LEFT


@pytest.mark.parametrize("transformed", [False, True], ids=["base", "reward-stack"])
def test_socialnav_env_step_after_close(tiny_world, tiny_data_dir, transformed):
    cfg = tiny_config(tiny_data_dir, num_envs=2)
    env = make_env(cfg, world=tiny_world) if transformed else make_base_env(cfg, world=tiny_world)
    td = env.reset()
    td[keys.ACTION] = torch.full((2,), TURN_LEFT, dtype=torch.int64)
    env.step(td.clone())
    env.close()
    with pytest.raises(RuntimeError, match=r"step\(\) after close\(\): create a new env"):
        env.step(td.clone())
    with pytest.raises(RuntimeError, match=r"reset\(\) after close\(\): create a new env"):
        env.reset()
    env.close()  # closing twice is fine


def test_gym_env_step_after_close(tiny_world, tiny_data_dir):
    env = gymnasium.make(ENV_ID, world=tiny_world, split="val", data_dir=str(tiny_data_dir), extra=dict(TINY_EXTRA),
                         resolution=16, renderer_threads=1)
    env.reset(seed=0)
    env.step(TURN_LEFT)
    env.close()
    with pytest.raises(RuntimeError, match=r"falcon/SocialNav-v0: step\(\) after close\(\): create a new env"):
        env.step(TURN_LEFT)
    with pytest.raises(RuntimeError, match=r"reset\(\) after close\(\)"):
        env.reset(seed=0)
    env.close()

"""Shared by the rerun stream tests: the ``rerun`` CLI beside this interpreter and a small val env to record."""

from __future__ import annotations

import sys
from pathlib import Path

from falcon.envs.config import EnvConfig
from falcon.envs.make_env import make_env, make_world

RERUN = Path(sys.executable).with_name("rerun")


def small_val_env(data_dir: Path, **env):
    """Two 16² sub-environments over a one-scene val split of 3 episodes, 12 steps at most (``env``: more EnvConfig)."""
    cfg = EnvConfig(num_envs=2, resolution=16, split="val", max_steps=12,
                    data_dir=str(data_dir), extra={"num_scenes": 1, "episodes_per_scene": 3}, **env)
    return make_env(cfg, seed=0, world=make_world(cfg))

"""TEST HELPER: the fake env tagged with the id of the process that steps it (for the collector-backend tests)."""

from __future__ import annotations

import os

import torch
from fake_socialnav_env import make_fake_env
from tensordict import TensorDictBase
from torchrl.data import Unbounded
from torchrl.envs import Transform

WORKER_PID = "worker_pid"


class WorkerPid(Transform):
    """Writes ``worker_pid`` (the stepping process's id, ``(B, 1)`` int64) at every reset and step."""

    def _stamp(self, td: TensorDictBase) -> TensorDictBase:
        return td.set(WORKER_PID, torch.full((*td.batch_size, 1), os.getpid(), dtype=torch.int64))

    def _call(self, td: TensorDictBase) -> TensorDictBase:
        return self._stamp(td)

    def _reset(self, td: TensorDictBase, td_reset: TensorDictBase) -> TensorDictBase:
        return self._stamp(td_reset)

    def transform_observation_spec(self, spec):
        spec[WORKER_PID] = Unbounded(shape=(*spec.shape, 1), dtype=torch.int64, device=spec.device)
        return spec


def make_pid_env(env_cfg, reward_cfg, seed: int):
    """``make_fake_env`` plus :class:`WorkerPid` (same signature as ``falcon.envs.make_env.make_env``)."""
    env = make_fake_env(env_cfg, reward_cfg, seed)
    env.append_transform(WorkerPid())
    return env

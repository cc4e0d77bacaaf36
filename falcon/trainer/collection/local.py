"""``collector.backend=local``: a torchrl ``Collector`` over the trainer's own batched env.

It steps the learner's policy modules in this process, so there are no
weights to send. :meth:`LocalCollection.start_segment` re-seeds the env and
builds a fresh ``Collector`` (which resets it): what a segment collects
depends on the segment seed and the weights only.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase

from falcon.trainer.build import EnvFactory, TrainingParts
from falcon.trainer.config import TrainConfig


def local_devices(trainer_device: str) -> dict:
    """Device arguments of the local ``Collector``: env on the CPU, policy and stored batch on ``trainer_device``."""
    device = torch.device(trainer_device)
    if device.type == "cpu":
        return {}
    return {"policy_device": device, "storing_device": device, "env_device": torch.device("cpu")}


class LocalCollection:
    """A torchrl ``Collector`` over the trainer's batched env and the learner's policy."""

    def __init__(self, env: EnvBase, policy: TensorDictModuleBase, frames_per_batch: int, device: str):
        self.env, self.policy, self.frames_per_batch, self.device = env, policy, frames_per_batch, device
        self.collector: Collector | None = None
        self._iterator = None

    def start_segment(self, seed: int) -> None:
        """A fresh collector on the env re-seeded with ``seed`` (its construction resets every sub-env)."""
        self.close()
        self.env.set_seed(seed)
        # the env steps on the CPU; with a GPU policy the collector moves each step's data there
        self.collector = Collector(self.env, self.policy, frames_per_batch=self.frames_per_batch, total_frames=-1,
                                   auto_register_policy_transforms=True, **local_devices(self.device))
        self._iterator = iter(self.collector)

    def next_batch(self) -> TensorDictBase:
        """The next ``(num_envs, T)`` batch."""
        return next(self._iterator)

    def sync_weights(self) -> None:
        """Nothing to send: the collector steps the learner's own modules."""

    def policy_changed(self) -> None:
        """Nothing to send: the collector steps the learner's own modules (a state change is seen at once)."""

    def close(self) -> None:
        """Shuts the collector down (the env stays open for the next segment)."""
        if self.collector is not None:
            self.collector.shutdown(close_env=False)
            self.collector = self._iterator = None


def build(cfg: TrainConfig, parts: TrainingParts, env_factory: EnvFactory | None = None) -> LocalCollection:
    """The local collection over ``parts.env`` (``env_factory`` is unused: the env is already built)."""
    frames_per_batch = int(parts.env.batch_size[0]) * cfg.trainer.rollout_length
    return LocalCollection(parts.env, parts.collect_policy, frames_per_batch, cfg.trainer.device)

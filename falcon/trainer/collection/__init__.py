"""Where the PPO loop's batches come from: the trainer's batched env, or K workers (processes or Ray actors).

``collector.backend`` picks one of torchrl's collectors (nothing home-made),
one module each, named in :data:`BACKENDS`:

- ``local`` (:mod:`.local`): :class:`torchrl.collectors.Collector` over the
  trainer's own batched env, stepping the learner's policy modules in this process;
- ``multiprocess`` (:mod:`.multiprocess`): :class:`torchrl.collectors.MultiSyncCollector`
  with ``collector.num_workers`` = K processes on this machine;
- ``ray`` (:mod:`.ray`): :class:`torchrl.collectors.distributed.RayCollector`
  (synchronous) with K actors on a Ray cluster.

The worker backends share :mod:`.workers` (each worker's env factory, weight
sync, replacing dead workers). Every backend returns the same ``(env.num_envs,
T)`` batch on ``trainer.device`` and restarts collection from a seed at each
segment (:meth:`start_segment`), so a segment's batches depend on its seed and
the weights only, for every backend. With ``trainer.policy_lag=1``
:mod:`.overlap` wraps the backend (``local``: one worker process) and
collects the next batch during the update. Imports run one way: this table
→ :mod:`.overlap` → the backend modules → :mod:`.workers`.
"""

from __future__ import annotations

from collections.abc import Callable

from falcon.trainer.build import EnvFactory, TrainingParts
from falcon.trainer.collection import local, multiprocess, overlap, ray
from falcon.trainer.collection.workers import CollectorFailure
from falcon.trainer.config import TrainConfig

__all__ = ["BACKENDS", "CollectorFailure", "make_collection"]

#: collector.backend -> builder ``(cfg, parts, env_factory) -> collection``
BACKENDS: dict[str, Callable] = {"local": local.build, "multiprocess": multiprocess.build, "ray": ray.build}


def make_collection(cfg: TrainConfig, parts: TrainingParts, env_factory: EnvFactory | None = None):
    """The collection of ``cfg.collector.backend`` (config validated); call before hooking anything onto the policy.

    ``trainer.policy_lag=1``: an :class:`~.overlap.OverlappedCollection` over that backend.
    """
    if cfg.trainer.policy_lag == 1:
        return overlap.build(cfg, parts, env_factory, BACKENDS)
    return BACKENDS[cfg.collector.backend](cfg, parts, env_factory)

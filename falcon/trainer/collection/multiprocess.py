"""``collector.backend=multiprocess``: torchrl's ``MultiSyncCollector``, one spawned process per worker.

``collector.num_workers`` = K processes on this machine, each stepping its
share of the sub-envs with a CPU copy of the policy (:mod:`.workers`).

torchrl starts its workers (and makes their queues and shared arrays) with
the process's global multiprocessing start method. Inside a process that a
pool started, e.g. a loky worker of Hydra's joblib launcher, that method is
the pool's own (``"loky"``: ``Process._bootstrap`` forces a child's start
method to its parent's), whose pickler cannot send multiprocessing's shared
arrays (``cannot pickle 'mmap.mmap' object``, torchrl's "A non-serializable
object was passed to the collector workers"); :func:`torchrl_start_method`
then starts them with ``"spawn"``, torchrl's own default in a plain run.
"""

from __future__ import annotations

import contextlib
import multiprocessing

import torch
from torchrl.collectors import MultiSyncCollector

from falcon.trainer.build import EnvFactory, TrainingParts
from falcon.trainer.collection.workers import WorkerCollection, worker_env_factories
from falcon.trainer.config import TrainConfig


#: the start methods torchrl's multi-process collectors start their workers with
TORCHRL_START_METHODS = ("spawn", "fork", "forkserver")


@contextlib.contextmanager
def torchrl_start_method():
    """Within: a global start method torchrl can start workers with (``"spawn"`` for any other), restored after.

    An unset method is left to torchrl (it sets ``"spawn"``, as in a plain run).
    """
    current = multiprocessing.get_start_method(allow_none=True)
    if current is None or current in TORCHRL_START_METHODS:
        yield
        return
    multiprocessing.set_start_method("spawn", force=True)
    try:
        yield
    finally:  # (the queues and processes made meanwhile keep their spawn context)
        multiprocessing.set_start_method(current, force=True)


class MultiprocessCollection(WorkerCollection):
    """K worker processes on this machine; dead ones are found by their process handles."""

    def _make_collector(self) -> MultiSyncCollector:
        from torchrl.weight_update import SharedMemWeightSyncScheme

        # atomic: a worker keeps a private copy and sees new weights only when sync_weights sends them
        self._scheme = SharedMemWeightSyncScheme(atomic=True)
        with torchrl_start_method():  # (its workers start in the constructor)
            return MultiSyncCollector(
                self.env_factories, self.template, frames_per_batch=self.frames_per_batch, total_frames=-1,
                device="cpu", cat_results="stack",
                num_threads=torch.get_num_threads(),  # (the default would lower this process's threads)
                num_sub_threads=self.cfg.collector.worker_threads, auto_register_policy_transforms=True,
                weight_sync_schemes={"policy": self._scheme})

    def _a_worker_died(self) -> bool:
        for proc in self.collector.procs:
            try:
                if not proc.is_alive():
                    return True
            except ValueError:  # closed: torchrl closes a failed worker's process handle
                return True
        return False

    def _shutdown(self) -> None:
        threads = torch.get_num_threads()
        try:
            self.collector.shutdown()
        finally:
            self._scheme.shutdown()  # left to __del__ at interpreter exit, it hangs starting a queue thread
            torch.set_num_threads(threads)  # MultiSyncCollector.shutdown raises this process's thread count
            self.collector = self._iterator = None


def build(cfg: TrainConfig, parts: TrainingParts, env_factory: EnvFactory | None = None) -> MultiprocessCollection:
    """K worker processes, each building its env with ``env_factory`` (default: ``make_env``)."""
    return MultiprocessCollection(cfg, parts.collect_policy, worker_env_factories(cfg, parts, env_factory),
                                  cfg.trainer.device)

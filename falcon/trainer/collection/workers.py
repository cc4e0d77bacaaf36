"""What every worker backend shares: the worker's env factory and the K-worker collection base.

Worker k builds its own batched env of ``env.num_envs / K`` sub-envs from a
picklable :class:`WorkerEnvFactory` and steps a CPU copy of the policy beside
the simulator; after each PPO update :meth:`WorkerCollection.sync_weights`
sends the learner's weights to every copy. The learner stays in the trainer's
process (on ``trainer.device``). Every backend returns the same batch: shape
``(env.num_envs, T)``, whole T-step sequences (rows ``k·B/K … (k+1)·B/K − 1``
from worker k), on ``trainer.device``, so the recurrent minibatches are unchanged.

Segments (exact resume, see ``ppo_loop.py``): the worker backends keep their
workers and call the collector's ``set_seed``, which seeds worker k's env
*and* its torch RNG (its policy copy samples actions from it) with the k-th
seed chained from the segment seed, then resets every env.

Lost workers: when a worker process or actor dies, the others are stopped and
K new workers, started from the learner's current weights, collect the next
batch (never half-way through an update), up to ``collector.max_worker_restarts``
times per run; past that :class:`CollectorFailure` stops the run, and the
trainer writes a full checkpoint first (``resume=true`` continues it).
"""

from __future__ import annotations

import abc
import copy
import dataclasses
import logging
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import Compose, EnvBase, InitTracker, Transform, TransformedEnv

from falcon import keys
from falcon.envs.config import EnvConfig
from falcon.envs.transforms.stack import RewardConfig
from falcon.sim.camera.depth import available_cores
from falcon.trainer.allocator import reuse_freed_memory
from falcon.trainer.build import EnvFactory, TrainingParts, default_env_factory
from falcon.trainer.config import TrainConfig
from falcon.trainer.interrupts import ignore_in_worker

log = logging.getLogger(__name__)


class CollectorFailure(RuntimeError):
    """Collection workers died more often than ``collector.max_worker_restarts`` allows."""


class SeededWorkerEnv(TransformedEnv):
    """A worker's env: :meth:`set_seed` also seeds the worker process's torch RNG, which its policy copy samples from.

    (torchrl's multi-process worker seeds torch itself on ``set_seed``; a Ray
    worker's ``Collector.set_seed`` seeds only the env.)
    """

    def set_seed(self, seed: int | None = None, static_seed: bool = False) -> int | None:
        if seed is not None:
            torch.manual_seed(seed)
        return super().set_seed(seed, static_seed=static_seed)


@dataclass
class WorkerEnvFactory:
    """Picklable ``() -> env``, run inside a worker: ``env_factory(env_cfg, reward_cfg, seed)`` + the policy's transforms.

    ``env_factory`` must pickle by reference (a module-level function such as
    :func:`falcon.envs.make_env.make_env`), importable in the worker.
    """

    env_factory: EnvFactory  # (env_cfg, reward_cfg, seed) -> batched env
    env_cfg: EnvConfig  # the worker's share of the sub-envs (num_envs = env.num_envs / K)
    reward_cfg: RewardConfig  # SPEC §4 reward weights
    seed: int  # construction seed (every segment re-seeds through set_seed)
    primer: Transform  # the trunk's recurrent-state primer (a clone is appended)
    threads: int = 1  # torch intra-op threads of the worker process
    reuse_freed_memory: bool = False  # trainer.reuse_freed_memory (same default), applied in the worker process

    def __call__(self) -> EnvBase:
        ignore_in_worker()  # the group's Ctrl-C: the trainer finishes the update with this worker, then stops it
        torch.set_num_threads(self.threads)
        if self.reuse_freed_memory:
            reuse_freed_memory()
        env = self.env_factory(self.env_cfg, self.reward_cfg, self.seed)
        transforms = [] if keys.IS_INIT in env.observation_spec.keys() else [InitTracker()]
        return SeededWorkerEnv(env, Compose(*transforms, self.primer.clone()))


def worker_renderer_threads(cfg: TrainConfig) -> int:
    """Ray-casting threads of each worker's renderer when ``env.renderer_threads`` is null: its share of the cores.

    ``multiprocess``: this machine's cores over the K workers (K renderers each
    on every core would oversubscribe them; on against off, i.e.
    ``env.renderer_threads`` set to the core count: BENCHMARKS.md "Collection
    workers' renderer threads"); ``ray``: the ``collector.cpus_per_worker``
    each actor reserves. The images do not depend on the thread count (each
    ray is cast alone).
    """
    c = cfg.collector
    if c.backend == "ray":
        return max(1, int(c.cpus_per_worker))
    return max(1, available_cores() // c.num_workers)


def worker_env_factories(cfg: TrainConfig, parts: TrainingParts, env_factory: EnvFactory | None) -> list[WorkerEnvFactory]:
    """One factory per worker, each for ``env.num_envs / collector.num_workers`` sub-envs, construction seeds ``seed + k``.

    A null ``env.renderer_threads`` becomes the worker's share of the cores (:func:`worker_renderer_threads`).
    """
    workers = cfg.collector.num_workers
    threads = cfg.env.renderer_threads if cfg.env.renderer_threads is not None else worker_renderer_threads(cfg)
    share = dataclasses.replace(cfg.env, num_envs=cfg.env.num_envs // workers, renderer_threads=threads)
    return [WorkerEnvFactory(env_factory or default_env_factory, share, cfg.reward, cfg.seed + k, parts.net.make_primer(),
                             cfg.collector.worker_threads, cfg.trainer.reuse_freed_memory) for k in range(workers)]


class WorkerCollection(abc.ABC):
    """K workers, each with its own batched env and a CPU copy of the policy (``multiprocess`` and ``ray``).

    Args:
        cfg: the run's config (``collector``, ``env.num_envs``, ``trainer.rollout_length``).
        policy: the learner's collection policy (trunk + critic + sampling actor).
        env_factories: one :class:`WorkerEnvFactory` per worker.
        device: ``trainer.device``, where the batches are delivered.
    """

    #: exceptions meaning that a worker died: the workers are then replaced (up to ``collector.max_worker_restarts``)
    worker_errors: tuple[type[BaseException], ...] = ()

    def __init__(self, cfg: TrainConfig, policy: TensorDictModuleBase, env_factories: list[WorkerEnvFactory],
                 device: str):
        self.cfg = cfg
        self.policy = policy
        # the workers' copy, taken before the trainer hooks anything onto the learner's policy
        self.template = copy.deepcopy(policy).to("cpu")
        self.env_factories = env_factories
        self.num_workers = len(env_factories)
        self.envs_per_worker = cfg.env.num_envs // self.num_workers
        self.rollout_length = cfg.trainer.rollout_length
        self.frames_per_batch = cfg.env.num_envs * cfg.trainer.rollout_length
        self.device = torch.device(device)
        self.collector = None
        self._iterator = None
        self._seed: int | None = None
        self._lost: str | None = None  # why the last workers were lost, until they are replaced
        self.restarts = 0

    # --- what a backend provides ------------------------------------------------------
    @abc.abstractmethod
    def _make_collector(self):
        """The torchrl multi-worker collector over :attr:`env_factories` and :attr:`template`."""

    @abc.abstractmethod
    def _shutdown(self) -> None:
        """Stops the workers and drops :attr:`collector`."""

    @abc.abstractmethod
    def _a_worker_died(self) -> bool:
        """Whether a worker of :attr:`collector` is gone."""

    def _reseed(self, seed: int) -> None:
        """Seeds every worker (env + torch RNG, chained seeds) and resets every env."""
        self.collector.set_seed(seed)  # MultiSyncCollector.set_seed resets the envs too

    # --- the interface the PPO loop drives --------------------------------------------
    def weights(self) -> TensorDictBase:
        """The learner's current policy weights, on the CPU (what the workers receive)."""
        return TensorDict.from_module(self.policy).data.to("cpu")

    def _build(self) -> None:
        if self._lost is not None:  # replacing dead workers, within the limit
            limit = self.cfg.collector.max_worker_restarts
            if self.restarts >= limit:
                raise CollectorFailure(f"a collection worker died ({self._lost}) after {self.restarts} restart(s) in "
                                       f"this run (collector.max_worker_restarts={limit})")
            self.restarts += 1
            log.warning("a collection worker died (%s): starting %d new workers (restart %d of at most %d)",
                        self._lost, self.num_workers, self.restarts, limit)
            self._lost = None
        self.weights().to_module(self.template)  # fresh workers start from the learner's current weights
        self.collector = self._make_collector()
        self._iterator = iter(self.collector)
        self.collector.update_policy_weights_(self.weights())
        if self.restarts:  # new workers after a failure: a seed distinct from the segment's (the batch is collected anew)
            self._reseed(int(np.random.SeedSequence([self._seed or 0, self.restarts]).generate_state(1, np.uint32)[0]))

    def _run(self, action, *, defer_failure: bool = False):
        """``action()``, starting the workers first if needed and replacing them when one has died.

        With ``defer_failure`` a dead worker only stops the others: they are
        replaced (or :class:`CollectorFailure` raised) at the next call
        without it, i.e. before the next collection, never half-way through an
        update.
        """
        while True:
            try:
                if self.collector is None:
                    self._build()
                return action()
            except Exception as err:
                # a dead worker surfaces as the backend's own error, or as any error of a collector
                # (or of its weight transport) that finds a worker gone
                if not (isinstance(err, self.worker_errors) or (self.collector is not None and self._a_worker_died())):
                    raise
                text = str(err).strip()
                self._drop_workers(f"{type(err).__name__}: {text.splitlines()[0] if text else 'no message'}")
                if defer_failure:
                    return None

    def _drop_workers(self, reason: str) -> None:
        """Stops what is left of the workers; they are replaced before the next collection."""
        self._lost = reason
        try:
            self._shutdown()
        except Exception as err:  # noqa: BLE001 (the dead worker can make the shutdown fail too; go on regardless)
            log.warning("shutting the failed collector down raised %r", err)
            self.collector = self._iterator = None

    def start_segment(self, seed: int) -> None:
        """Re-seeds and resets every worker (the workers are started on the first segment)."""
        self._seed = seed
        self._run(lambda: self._reseed(seed))

    def next_batch(self) -> TensorDictBase:
        """The next ``(num_envs, T)`` batch on ``trainer.device``."""
        batch = self._run(lambda: next(self._iterator))
        expected = (self.num_workers, self.envs_per_worker, self.rollout_length)
        if tuple(batch.shape) != expected:
            raise RuntimeError(f"{type(self.collector).__name__} returned a batch of shape {tuple(batch.shape)}; "
                               f"expected (workers, sub-envs per worker, T) = {expected}")
        batch = batch.reshape(self.num_workers * self.envs_per_worker, self.rollout_length)
        return batch if self.device.type == "cpu" else batch.to(self.device)

    def sync_weights(self) -> None:
        """Sends the learner's weights to every worker's policy copy (new workers get them when they start)."""
        if self.collector is None:
            return
        if self._a_worker_died():  # (sending to a dead worker can wait a minute for its acknowledgment)
            self._drop_workers("a worker was found dead before the weight sync")
            return
        self._run(lambda: self.collector.update_policy_weights_(self.weights()), defer_failure=True)

    def close(self) -> None:
        """Stops the workers (a later :meth:`start_segment` starts new ones)."""
        if self.collector is not None:
            self._shutdown()

"""``trainer.policy_lag=1``: the next batch is collected while the learner updates, with the weights before the update.

The PPO loop takes batch k, starts the collection of batch k+1
(:meth:`OverlappedCollection.prefetch`) and runs update k meanwhile, so batch
k+1 is collected by the weights before update k: one update of policy lag, as
IMPALA- and DD-PPO-style learners accept. Its ``action_log_prob`` is recorded
at collection time, by that behaviour policy, so PPO's importance ratio
(learner / behaviour) stays right.

The collector steps a *behaviour copy* of the learner's policy: the
optimizer's in-place steps never reach a rollout in flight, and the copy (and
the workers' copies behind it) get the learner's weights only between two
collections (:meth:`OverlappedCollection._refresh`; torchrl's shared-memory
scheme would otherwise apply new weights between two policy calls of a rollout).

Where the collection runs: the worker backends (``multiprocess``, ``ray``)
as they are, a trainer thread only waiting on their ``next()``;
``collector.backend=local`` as one torchrl worker process
(:class:`~falcon.trainer.collection.multiprocess.MultiprocessCollection`, one
``MultiSyncCollector`` worker with its own env and policy copy; a trainer
thread would share the GIL and the torch RNG with the update). What the
overlap gains: BENCHMARKS.md "Training throughput", the rows "tiny 64², whole
machine" (``policy_lag=1``) against "tiny 64², whole machine, no overlap"
(``policy_lag=0``), measured in one run. With
``trainer.num_threads`` null the learner takes half the cores
(:func:`learner_threads`) and that process's renderer the rest.

Segments (exact resume, ``ppo_loop.py``): the loop never prefetches across
a segment boundary or past the last update, so each segment starts on fresh
envs as with ``policy_lag=0``, and a resumed run collects what the
uninterrupted one did. :meth:`OverlappedCollection.close` waits for a batch
in flight (at most one collection), then stops the workers.
"""

from __future__ import annotations

import copy
import dataclasses
import logging
import time
from concurrent.futures import Future, ThreadPoolExecutor

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase

from falcon.sim.camera.depth import available_cores
from falcon.trainer.build import EnvFactory, TrainingParts
from falcon.trainer.config import TrainConfig

log = logging.getLogger(__name__)


def learner_threads() -> int:
    """The learner's torch threads with ``policy_lag=1`` and ``trainer.num_threads`` null: half the cores."""
    return max(1, available_cores() // 2)


class OverlappedCollection:
    """A backend's collection (``inner``) over a behaviour copy of the policy, one batch collected ahead on request.

    Args:
        inner: the backend's collection, built over ``behaviour``.
        learner: the learner's collection policy (trunk + critic + sampling actor).
        behaviour: the copy of ``learner`` that ``inner`` collects with.
    """

    def __init__(self, inner, learner: TensorDictModuleBase, behaviour: TensorDictModuleBase):
        self.inner, self.learner, self.behaviour = inner, learner, behaviour
        self._executor = ThreadPoolExecutor(1, thread_name_prefix="falcon-prefetch")
        self._pending: tuple[Future, int] | None = None  # the batch in flight and its behaviour weights' version
        self.learner_version = 0  # learner updates (sync_weights calls) since this collection was built
        self._behaviour_version: int | None = None  # learner_version the behaviour weights were copied at
        self.batch_lag = 0  # updates between the last batch's behaviour weights and the learner's, at its delivery
        self.batch_seconds = 0.0  # wall time of the last batch's collection (in the background when prefetched)

    @property
    def collector(self):
        """The torchrl collector of the backend (None when stopped)."""
        return self.inner.collector

    @property
    def in_flight(self) -> bool:
        """Whether a batch is being collected ahead (:meth:`prefetch`) and not yet taken."""
        return self._pending is not None

    def _refresh(self) -> None:
        """The learner's weights into the behaviour copy and on to the workers' copies (nothing in flight)."""
        if self._behaviour_version == self.learner_version:
            return
        TensorDict.from_module(self.behaviour).data.update_(TensorDict.from_module(self.learner).data)
        self.inner.sync_weights()
        self._behaviour_version = self.learner_version

    def _collect(self) -> tuple[TensorDictBase, float]:
        t0 = time.perf_counter()
        batch = self.inner.next_batch()
        return batch, time.perf_counter() - t0

    def start_segment(self, seed: int) -> None:
        """Re-seeds and resets the envs (see the backend), with the learner's current weights."""
        self._drain()
        self._refresh()
        self.inner.start_segment(seed)

    def next_batch(self) -> TensorDictBase:
        """The prefetched batch (waiting for it if needed), else one collected now with the learner's weights."""
        if self._pending is None:
            self._refresh()
            batch, self.batch_seconds = self._collect()
            version = self._behaviour_version
        else:
            future, version = self._pending
            try:
                batch, self.batch_seconds = future.result()
            except Exception:
                self._pending = None
                raise
            self._pending = None  # (not before: a second Ctrl-C while waiting leaves it to close() to wait for)
        self.batch_lag = self.learner_version - version
        return batch

    def prefetch(self) -> None:
        """Starts collecting the next batch in the background, with the learner's weights as they are now."""
        if self._pending is not None:
            raise RuntimeError("a batch is already in flight: take it with next_batch() first")
        self._refresh()
        self._pending = (self._executor.submit(self._collect), self._behaviour_version)

    def sync_weights(self) -> None:
        """Counts a learner update; its weights reach the behaviour copy before the next collection starts."""
        self.learner_version += 1

    def policy_changed(self) -> None:
        """The learner's policy state changed without an update (DAgger's β): the copy gets it before the next collection."""
        self._behaviour_version = None

    def _drain(self) -> None:
        """Waits for the batch in flight, if any, and drops it (its error too: the collection is being stopped)."""
        if self._pending is None:
            return
        (future, _), self._pending = self._pending, None
        try:
            future.result()
        except Exception as err:  # noqa: BLE001 (the workers are stopped next; a next segment starts new ones)
            log.warning("the batch collected ahead failed while the collection was stopped: %r", err)

    def close(self) -> None:
        """Waits for the batch in flight (at most one collection), then stops the backend's workers."""
        try:
            self._drain()
        finally:
            self.inner.close()


def collection_process_config(cfg: TrainConfig) -> TrainConfig:
    """``local`` with ``policy_lag=1``: the config of one ``multiprocess`` worker.

    A null ``env.renderer_threads`` gets the cores the learner leaves (on 2
    cores, 1 renderer thread beside a 1-thread learner measured ahead of 2).
    """
    renderer = cfg.env.renderer_threads
    if renderer is None:
        renderer = max(1, available_cores() - torch.get_num_threads())  # (the trainer has set the learner's threads)
    return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, renderer_threads=renderer),
                               collector=dataclasses.replace(cfg.collector, backend="multiprocess", num_workers=1))


def build(cfg: TrainConfig, parts: TrainingParts, env_factory: EnvFactory | None,
          builders: dict) -> OverlappedCollection:
    """The overlapped collection: ``builders[backend]`` over a behaviour copy (``local``: one worker process)."""
    behaviour = copy.deepcopy(parts.collect_policy)
    inner_parts = dataclasses.replace(parts, collect_policy=behaviour)
    if cfg.collector.backend == "local":
        inner = builders["multiprocess"](collection_process_config(cfg), inner_parts, env_factory)
    else:
        inner = builders[cfg.collector.backend](cfg, inner_parts, env_factory)
    return OverlappedCollection(inner, parts.collect_policy, behaviour)

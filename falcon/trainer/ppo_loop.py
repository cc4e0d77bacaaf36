"""The PPO training loop (SPEC §7): collect, GAE, epochs over sequence minibatches, log, checkpoint.

One update:

1. a torchrl collector (``collector.backend``: the batched env here, or K
   worker processes / Ray actors, see ``collection/``) steps the env for
   ``rollout_length`` steps with trunk + critic + sampling actor, giving a
   ``(B, T)`` batch with ``V(s_t)`` already computed (one trunk pass per frame);
2. per-batch callbacks run (debug streams, see ``callbacks.py``);
3. GAE (γ, λ) with recurrent bootstrapping (``advantage.py``);
4. ``ppo_epochs`` passes over ``num_minibatches`` minibatches of whole
   sequences (the batch split along B), each a forward of the loss, one
   backward of the sum of its ``loss_*`` terms, grad-norm clip, Adam step;
5. the new weights sent to the collection workers (worker backends only);
6. scalars logged, progress bar advanced, checkpoints every ``checkpoint_every`` updates.

``trainer.policy_lag=1`` overlaps 1 and 3-4: right after taking batch k the
collection of batch k+1 starts in the background with the weights before
update k (``collection/overlap.py``), and update k runs meanwhile; the next
step waits only for what the update did not hide (``time/collect_wait_s``).
``train/policy_lag`` logs each batch's lag: 0 for a segment's first batch,
1 for a prefetched one.

Exact resume: the run is cut into segments of ``checkpoint_every`` updates.
Each segment starts collection on the env(s) re-seeded from
``(seed, update)`` and fully reset, right after the checkpoint of that update
was written (``collection/`` says how for each backend). A resumed run
restores the checkpoint (weights, optimizer, RNG states, counters) and
starts the same segment the same way, so everything it computes afterwards
equals the uninterrupted run (with ``policy_lag=1`` no batch is collected
ahead across a segment boundary, so this holds too). The price: episodes running
at a checkpoint boundary are cut (their last step still bootstraps from the
critic, so advantages stay unbiased). ``resume=true`` checks the config
given against the one saved in the checkpoint and passes over an unreadable
newest checkpoint (``resume.py``).

Stopping early: Ctrl-C (SIGINT) or SIGTERM lets the current update finish,
writes a full checkpoint of it and raises :class:`TrainingInterrupted`
(``interrupts.py``; with ``policy_lag=1`` the batch in flight is waited for
and dropped, then the workers stopped, as on any way out); an interrupted
run writes no ``summary.json`` (that file marks a finished run;
``falcon-report`` reads an unfinished one from ``metrics.jsonl``). A write
that fails for the file system's sake (full disk, permissions) raises
:class:`RunWriteError` (``run_dir.py``).
"""

from __future__ import annotations

import logging
import time
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import torch
from tensordict import TensorDictBase
from tqdm.auto import tqdm

from falcon import keys
from falcon.checkpoints import save_policy_checkpoint
from falcon.errors import FalconInputError
from falcon.runfiles import SUMMARY_FILE
from falcon.trainer.advantage import ADVANTAGE, VALUE_TARGET, compute_gae
from falcon.trainer.allocator import reuse_freed_memory
from falcon.trainer.build import EnvFactory, build_training, config_summary
from falcon.trainer.callbacks import BatchCallback, close_callbacks, make_viz_callback
from falcon.trainer.checkpoint import (CheckpointDir, init_policy_from, restore_full_checkpoint, save_full_checkpoint,
                                      scratch_reason, start_checkpoint)
from falcon.trainer.collection import CollectorFailure, make_collection
from falcon.trainer.collection.overlap import OverlappedCollection, learner_threads
from falcon.trainer.config import TrainConfig, validate_config
from falcon.trainer.episode_stats import batch_statistics
from falcon.trainer.interrupts import InterruptGuard, StopNow, TrainingInterrupted
from falcon.trainer.loggers import RunLogger
from falcon.trainer.memory_cap import FreeMemoryCap
from falcon.trainer.resume import check_resumed_config, newest_readable_full
from falcon.trainer.run_dir import check_writable, writing
from falcon.trainer.seeding import seed_everything, segment_seed

log = logging.getLogger(__name__)


def learning_rate(t, frames: int) -> float:
    """The learning rate of an update that starts after ``frames`` frames (``trainer.lr_decay``; a function of
    the restored frame count, so a resumed run's schedule is the uninterrupted one's)."""
    if t.lr_decay == "linear":
        return t.lr * max(0.0, 1.0 - frames / t.total_frames)
    return t.lr


def sequence_minibatches(batch: TensorDictBase, num_minibatches: int) -> list[TensorDictBase]:
    """Splits a ``(B, T)`` batch into ``num_minibatches`` groups of whole sequences (random rows, torch RNG)."""
    order = torch.randperm(batch.shape[0])
    return [batch[idx] for idx in order.tensor_split(num_minibatches)]


def value_statistics(batch: TensorDictBase) -> dict[str, float]:
    """Critic diagnostics of a batch after GAE (before the update): explained variance, means."""
    value = batch.get(keys.STATE_VALUE).double()
    target = batch.get(VALUE_TARGET).double()
    advantage = batch.get(ADVANTAGE).double()
    var = float(target.var())
    return {
        "value/explained_variance": 1.0 - float((target - value).var()) / var if var > 0 else float("nan"),
        "value/mean": float(value.mean()), "value/target_mean": float(target.mean()),
        "advantage/mean": float(advantage.mean()), "advantage/std": float(advantage.std()),
    }


class _Stopwatch:
    """Accumulates the wall time spent inside a module's forward (forward hooks)."""

    def __init__(self, module: torch.nn.Module):
        self.seconds = 0.0
        self._t0 = 0.0
        module.register_forward_pre_hook(self._start)
        module.register_forward_hook(self._stop)

    def _start(self, *_):
        self._t0 = time.perf_counter()

    def _stop(self, *_):
        self.seconds += time.perf_counter() - self._t0

    def take(self) -> float:
        seconds, self.seconds = self.seconds, 0.0
        return seconds


class PPOTrainer:
    """A training run: builds everything from ``cfg``, trains, checkpoints, logs.

    Args:
        cfg: the run's config (validated here, before any work).
        run_dir: the run's folder (Hydra's run dir): ``metrics.jsonl``,
            ``summary.json``, ``logs/`` and ``checkpoints/``.
        env_factory: ``(env_cfg, reward_cfg, seed) -> env``; default the real SocialNav env.
        callbacks: extra per-batch callbacks (see ``callbacks.py``), called after the ``viz`` stream's.
    """

    def __init__(self, cfg: TrainConfig, run_dir: str | Path, *, env_factory: EnvFactory | None = None,
                 callbacks: Sequence[BatchCallback] = ()):
        self.cfg = validate_config(cfg)
        self.run_dir = Path(run_dir)
        check_writable(self.run_dir)
        self.env_factory = env_factory
        t = cfg.trainer
        if t.num_threads is not None:
            torch.set_num_threads(t.num_threads)
        elif t.policy_lag == 1:  # the collection runs at the same time: it keeps the other cores
            torch.set_num_threads(learner_threads())
        if t.reuse_freed_memory:
            reuse_freed_memory()
        self.memory_cap = FreeMemoryCap(t.free_memory_slack_mib)
        self.checkpoints = CheckpointDir(self.run_dir / "checkpoints", keep_full=t.keep_full_checkpoints)
        resume_from, payload = self._resume_from()
        seed_everything(cfg.seed)
        self.parts = build_training(cfg, env_factory)
        self.net, self.env, self.loss = self.parts.net, self.parts.env, self.parts.loss
        self.optimizer = self.parts.optimizer
        self.aux_heads = self.parts.aux_heads
        self.num_envs = int(self.env.batch_size[0])
        self.frames_per_batch = self.num_envs * t.rollout_length
        self.update = self.frames = self.episodes = 0
        self._saved_update: int | None = None  # the update of the newest full checkpoint on disk known good
        self.started_from = "scratch"
        if resume_from is not None:
            counters = restore_full_checkpoint(payload, net=self.net, aux_heads=self.aux_heads,
                                               optimizer=self.optimizer, path=resume_from)
            del payload
            self.update, self.frames, self.episodes = counters["update"], counters["frames"], counters["episodes"]
            self.started_from = f"resume:{resume_from}"
            self._saved_update = self.update  # (its file was just read back)
            log.info("resumed from %s at update %d (%d frames)", resume_from, self.update, self.frames)
        elif (start := start_checkpoint(cfg)) is not None:
            init_policy_from(self.net, start, reset_critic=cfg.reset_critic)
            self.started_from = f"init_from:{cfg.init_from}" + (f" ({start})" if start != cfg.init_from else "")
        elif cfg.env.humans:  # SocialNav from scratch: the paper fine-tunes a PointNav policy (SPEC §7)
            log.warning("the policy starts from scratch (random initialisation)%s; the paper fine-tunes a PointNav "
                        "start (init_from=pretrained:NAME or a policy checkpoint)", scratch_reason(cfg))
        else:
            log.info("no init_from checkpoint: the policy starts from scratch (random initialisation)")
        self.callbacks: list[BatchCallback] = []
        viz = make_viz_callback(cfg.viz.name, cfg.viz.options, self.run_dir)
        if viz is not None:
            self.callbacks.append(viz)
        self.callbacks.extend(callbacks)
        self.collection = make_collection(cfg, self.parts, env_factory)  # (before the stopwatch hooks the policy)
        self.logger = RunLogger(self.run_dir, cfg.logger.backend, exp_name=cfg.name, hparams=config_summary(cfg),
                                resume_update=(self.update, self.frames) if resume_from is not None else None,
                                project=cfg.logger.project)
        self.overlapped = isinstance(self.collection, OverlappedCollection)
        self.policy_clock = _Stopwatch(self.parts.collect_policy)
        self._segment_update: int | None = None
        self._stop_requested = False

    # --- setup helpers ----------------------------------------------------------------
    def _resume_from(self) -> tuple[Path | None, dict | None]:
        """The full checkpoint ``resume=true`` continues from and its payload, its config checked (see ``resume.py``)."""
        if not self.cfg.resume:
            latest = self.checkpoints.latest_full()
            if latest is not None:
                raise FalconInputError(
                    f"the run dir already holds checkpoints ({latest.name}); pass resume=true to continue it, "
                    "or choose another hydra.run.dir / seed", path=self.run_dir, field="resume")
            return None, None
        found = newest_readable_full(self.checkpoints)
        if found is None:
            log.warning("resume=true but %s holds no full checkpoint: starting a new run", self.checkpoints.root)
            return None, None
        path, payload = found
        check_resumed_config(payload.get("config") or {}, config_summary(self.cfg), self.cfg.resume_allow_changes, path)
        return path, payload

    def _counters(self) -> dict:
        return {"update": self.update, "frames": self.frames, "episodes": self.episodes,
                "segment_seed": segment_seed(self.cfg.seed, self.update)}

    def _start_segment(self) -> None:
        """Collection restarts on the re-seeded, fully reset env(s) (see the module docstring)."""
        self.collection.start_segment(segment_seed(self.cfg.seed, self.update))
        self._segment_update = self.update
        self.policy_clock.take()  # the collector's construction ran the policy once: not a collection step

    def _close_collector(self) -> None:
        self.collection.close()
        self._segment_update = None

    # --- the loop -------------------------------------------------------------------------
    def ppo_update(self, batch: TensorDictBase) -> dict[str, float]:
        """Epochs over sequence minibatches; returns the means of every scalar the loss reports (and ``train/lr``)."""
        t = self.cfg.trainer
        lr = learning_rate(t, self.frames)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        params = self.parts.parameters()
        warmup = self.update < t.critic_warmup_updates
        if warmup:  # the critic-only phase: the actor, its trunk and what it does stay as they were
            learning = {id(p) for m in (self.net.critic_head, self.parts.aux_heads) for p in m.parameters()}
            frozen = [p for p in params if id(p) not in learning]
        sums: dict[str, float] = defaultdict(float)
        steps = 0
        for _ in range(t.ppo_epochs):
            for minibatch in sequence_minibatches(batch, t.num_minibatches):
                out = self.loss(minibatch)
                total = sum(value for name, value in out.items() if name.startswith("loss_"))
                self.optimizer.zero_grad(set_to_none=True)
                if warmup:
                    sum(v for k, v in out.items() if k == "loss_critic" or k.startswith("loss_aux_")).backward()
                    for p in frozen:
                        p.grad = None  # (Adam skips a parameter without a gradient: no step, no moment decay)
                else:
                    total.backward()
                grad_norm = torch.nn.utils.clip_grad_norm_(params, t.max_grad_norm)
                self.optimizer.step()
                for name, value in out.items():
                    if value.numel() == 1:
                        sums[name] += float(value.detach())
                sums["loss_total"] += float(total.detach())
                sums["grad_norm"] += float(grad_norm)
                steps += 1
        return {f"train/{name}": value / steps for name, value in sums.items()} | {"train/lr": lr,
                                                                                   "train/critic_warmup": float(warmup)}

    def _prefetches(self, frames: int) -> bool:
        """Whether the next batch is collected during this update: ``policy_lag=1``, within the segment and the run."""
        t = self.cfg.trainer
        return (self.overlapped and (self.update + 1) % t.checkpoint_every != 0
                and self.frames + frames < t.total_frames and not self._stop_requested)

    def _before_collection(self, frames: int) -> None:
        """Called before the collection of the batch that starts after ``frames`` frames (here: nothing).

        A subclass sets the behaviour policy's state there (DAgger's β); with
        ``policy_lag=1`` it is called before the prefetch, while the learner
        still holds the weights before the update.
        """

    def _take_batch(self) -> tuple[TensorDictBase, dict]:
        """Batch k, with ``policy_lag=1`` the collection of batch k+1 started, and the per-batch callbacks run.

        Returns the batch and its timing: ``t0`` (when the step began),
        ``wait``, ``collect`` (its collection, in the background if
        prefetched), ``prefetch`` (starting the next one), ``lag``.
        """
        in_flight = self.overlapped and self.collection.in_flight
        if not in_flight:
            self._before_collection(self.frames)
        if self._segment_update is None or (self.update % self.cfg.trainer.checkpoint_every == 0
                                            and self._segment_update != self.update):
            self._start_segment()
        t0 = time.perf_counter()
        batch = self.collection.next_batch()
        frames = batch.numel()
        t_wait = time.perf_counter() - t0
        lag, t_collect, t_prefetch = 0, t_wait, 0.0
        if self.overlapped:
            lag, t_collect = self.collection.batch_lag, self.collection.batch_seconds
            t1 = time.perf_counter()
            if self._prefetches(frames):
                self._before_collection(self.frames + frames)
                self.collection.prefetch()  # batch k+1, collected by these weights (before update k) meanwhile
            t_prefetch = time.perf_counter() - t1  # (the weights go to the collection's copy first)
        info = {"update": self.update, "frames": self.frames + frames, "run_dir": self.run_dir, "trainer": self}
        for callback in self.callbacks:
            callback(batch, info)
        return batch, {"t0": t0, "wait": t_wait, "collect": t_collect, "prefetch": t_prefetch, "lag": lag}

    def train_step(self) -> dict[str, float]:
        """One update (collect, callbacks, GAE, PPO epochs); returns its scalars."""
        batch, timing = self._take_batch()
        t0, t_wait, t_collect, t_prefetch, lag = (timing[k] for k in ("t0", "wait", "collect", "prefetch", "lag"))
        frames = batch.numel()
        t_policy = self.policy_clock.take()
        t1 = time.perf_counter()
        compute_gae(batch, self.net.value, self.cfg.trainer.gamma, self.cfg.trainer.gae_lambda)
        t_gae = time.perf_counter() - t1
        t2 = time.perf_counter()
        scalars = value_statistics(batch)
        scalars.update(self.ppo_update(batch))
        t_update = time.perf_counter() - t2
        t3 = time.perf_counter()
        self.collection.sync_weights()  # the workers' policy copies get the new weights (local: nothing to send)
        t_sync = time.perf_counter() - t3 + t_prefetch
        scalars.update(batch_statistics(batch))
        del batch  # (its memory is free before the cap looks at RSS)
        self._count_update(scalars, frames)
        total = time.perf_counter() - t0
        scalars.update({
            "time/env_s": t_collect - t_policy, "time/policy_forward_s": t_policy, "time/gae_s": t_gae,
            "time/update_s": t_update, "time/weight_sync_s": t_sync, "fps/total": frames / total,
            "fps/collect": frames / t_collect, "time/collect_wait_s": t_wait, "train/policy_lag": float(lag),
            "episode/total": float(self.episodes),
        })
        return scalars

    def _count_update(self, scalars: dict, frames: int) -> None:
        """After an update (its batch already dropped): the memory cap's scalars, then the counters."""
        scalars.update(self.memory_cap.after_update())
        self.update += 1
        self.frames += frames
        self.episodes += int(scalars["episode/count"])

    def _write_failure_hint(self) -> str:
        latest = self.checkpoints.latest_full()
        where = f"from {latest.name}" if latest is not None else "(no full checkpoint yet: it starts anew)"
        return f"; free space or fix the permissions, then run again with resume=true to continue {where}"

    def save_checkpoint(self, final: bool = False) -> None:
        """Policy-only and full checkpoints of the current update (atomic); ``final`` adds ``policy_final.pt``."""
        meta = {"name": self.cfg.name, "seed": self.cfg.seed, **self._counters()}
        if final:
            path = self.checkpoints.policy_path("final")
            with writing("checkpoint", path, self._write_failure_hint):
                save_policy_checkpoint(path, self.net, meta)
            if self._saved_update == self.update:  # this update's checkpoint was just written
                return
        path = self.checkpoints.full_path(self.update)
        with writing("checkpoint", path, self._write_failure_hint):
            save_policy_checkpoint(self.checkpoints.policy_path(self.update), self.net, meta)
            save_full_checkpoint(path, net=self.net, aux_heads=self.aux_heads, optimizer=self.optimizer,
                                 counters=self._counters(), config=config_summary(self.cfg), meta=meta)
        self._saved_update = self.update
        self.checkpoints.prune()

    def request_stop(self) -> None:
        """Ends :meth:`train` after the current update, as if ``total_frames`` were reached (e.g. from a callback)."""
        self._stop_requested = True

    def _interrupted(self, signum: int) -> TrainingInterrupted:
        saved = self.checkpoints.full_path(self.update) if self._saved_update == self.update else None
        return TrainingInterrupted(signum, self.update, self.frames, saved)

    def train(self) -> dict:
        """Trains until ``trainer.total_frames``; returns the summary (also written to ``summary.json``).

        Raises :class:`TrainingInterrupted` on SIGINT / SIGTERM (after a full
        checkpoint of the update in progress, see ``interrupts.py``) and
        :class:`RunWriteError` when a file of the run cannot be written.
        """
        try:
            with InterruptGuard() as guard:
                return self._train(guard)
        except StopNow as stop:  # a second signal: out at once, the collectors and streams closed on the way
            raise self._interrupted(stop.signum) from None
        finally:
            self.logger.close()

    def _train(self, guard: InterruptGuard) -> dict:
        from falcon.trainer.validation import final_summary

        cfg = self.cfg
        total = cfg.trainer.total_frames
        t_start = time.perf_counter()
        frames_start = self.frames
        bar = tqdm(total=total, initial=min(self.frames, total), unit="frame", unit_scale=True, dynamic_ncols=True,
                   disable=not cfg.logger.progress_bar, desc=cfg.name)
        try:
            while self.frames < total and not self._stop_requested and guard.signum is None:
                scalars = self.train_step()
                if self.update % cfg.logger.log_every == 0:
                    with writing("metrics row", self.logger.metrics_path, self._write_failure_hint):
                        self.logger.log(scalars, update=self.update, frames=self.frames)
                bar.update(min(self.frames, total) - bar.n)
                bar.set_postfix(fps=f"{scalars['fps/total']:.0f}", upd=self.update,
                                succ=f"{scalars.get('episode/success', float('nan')):.2f}")
                if self.update % cfg.trainer.checkpoint_every == 0:
                    self.save_checkpoint()
        except CollectorFailure as err:
            self.save_checkpoint()  # the updates done so far survive the lost workers
            message = (f"{err}; training stopped at update {self.update} ({self.frames} frames) and wrote the full "
                       f"checkpoint {self.checkpoints.full_path(self.update)}: run again with resume=true to continue")
            log.error(message)
            raise CollectorFailure(message) from err
        finally:
            bar.close()
            self._close_collector()
            close_callbacks(self.callbacks)
        if guard.signum is not None:  # the update in progress is done: its checkpoint, then out
            self.save_checkpoint(final=self.frames >= total)
            raise self._interrupted(guard.signum)
        self.save_checkpoint(final=True)
        guard.immediate = True  # training is done and saved: a signal during validation stops at once
        wall = time.perf_counter() - t_start
        summary = final_summary(self, wall_seconds=wall, frames_this_run=self.frames - frames_start)
        with writing("summary", self.run_dir / SUMMARY_FILE, self._write_failure_hint):
            self.logger.write_summary(summary)
        return summary


def train(cfg: TrainConfig, run_dir: str | Path, *, env_factory: EnvFactory | None = None,
          callbacks: Sequence[BatchCallback] = ()) -> dict:
    """Builds a :class:`PPOTrainer` and runs it; returns the summary."""
    return PPOTrainer(cfg, run_dir, env_factory=env_factory, callbacks=callbacks).train()


"""DAgger from the A* oracle (``algorithm=dagger``): a competent PointNav policy without RL.

One update, on the PPO trainer's machinery (:class:`~falcon.trainer.ppo_loop.PPOTrainer`:
the same env, network, optimizer, checkpoints, logging, validation,
interrupts and resume):

1. β for this batch from the schedule (:func:`~falcon.trainer.imitation_config.beta_at`);
2. the local torchrl collector steps :class:`~falcon.trainer.imitation_policy.DAggerPolicy`:
   at every step the learner samples, the A* expert labels the state, and the
   expert's action is executed with probability β (per step), else the learner's.
   With ``trainer.policy_lag=1`` one collection process steps a copy of it,
   expert included, and collects batch k+1 (with its β and the weights before
   update k) while update k runs, as for PPO (``collection/overlap.py``; on
   against off: BENCHMARKS.md "DAgger training throughput");
3. ``trainer.ppo_epochs`` passes over ``trainer.num_minibatches`` minibatches of
   whole sequences (PPO's ``sequence_minibatches``), each one Adam step on the
   cross-entropy of the learner's logits on the expert's actions
   (:class:`~falcon.losses.imitation.ImitationLoss`, the trunk in recurrent mode);
4. scalars logged (``dagger/beta``, ``dagger/expert_share``,
   ``dagger/agreement``: the learner's greedy action equals the expert's on the
   batch, before the update), checkpoints every ``checkpoint_every`` updates.

The expert STOPs within the success distance, so STOP is learned like any
other label. Only the actor is trained; the critic head stays at its
initialisation in the checkpoints (policy-only checkpoints are PPO's format,
so ``init_from=`` and ``falcon-eval policy=`` read them; an RL fine-tuning
resets the critic by default). Exact resume falls out of PPO's segments: β
is a function of the restored frame count and the mixing coins come from the
restored torch RNG (with ``policy_lag=1``, from the collection process's, which
each segment seeds).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

from tensordict import TensorDictBase

from falcon import keys
from falcon.baselines.astar import AStarConfig, AStarPolicy
from falcon.errors import FalconInputError
from falcon.losses.imitation import EXPERT_ACTION, ImitationLoss
from falcon.trainer.build import EnvFactory
from falcon.trainer.callbacks import BatchCallback
from falcon.trainer.collection import make_collection
from falcon.trainer.config import TrainConfig
from falcon.trainer.episode_stats import batch_statistics
from falcon.trainer.imitation_config import beta_at
from falcon.trainer.imitation_policy import EXPERT_ACTED, EXPERT_SECONDS, LEARNER_SECONDS, DAggerPolicy
from falcon.trainer.ppo_loop import PPOTrainer

__all__ = ["DAggerTrainer", "dagger_statistics", "train"]


def dagger_statistics(batch: TensorDictBase, beta: float) -> dict[str, float]:
    """β, the share of steps the expert acted, and how often the learner's greedy action was the expert's."""
    agreement = (batch.get(keys.LOGITS).argmax(-1) == batch.get(EXPERT_ACTION)).double().mean()
    return {"dagger/beta": beta, "dagger/expert_share": float(batch.get(EXPERT_ACTED).double().mean()),
            "dagger/agreement": float(agreement)}


class DAggerTrainer(PPOTrainer):
    """A DAgger run: :class:`PPOTrainer`'s run with the behaviour policy, loss and update above.

    Args: as :class:`PPOTrainer`; ``cfg.algorithm`` must be ``dagger`` and the
    env a SocialNav env (the expert reads its maps).
    """

    def __init__(self, cfg: TrainConfig, run_dir: str | Path, *, env_factory: EnvFactory | None = None,
                 callbacks: Sequence[BatchCallback] = ()):
        if cfg.algorithm != "dagger":
            raise FalconInputError(f"invalid value {cfg.algorithm!r}; accepted: dagger (the DAgger trainer)",
                                   path="training config", field="algorithm")
        super().__init__(cfg, run_dir, env_factory=env_factory, callbacks=callbacks)
        self.expert = AStarPolicy.from_env(self.env, cfg=AStarConfig(stop_margin=cfg.imitation.expert_stop_margin))
        self.behaviour = DAggerPolicy(self.net, self.expert)
        self.loss = self.parts.loss = ImitationLoss(self.net.trunk, self.net.actor_head)
        # the collector steps learner + expert (the collection built for PPO has not started: no segment yet)
        self.collection.close()
        self.parts.collect_policy = self.behaviour
        self.collection = make_collection(cfg, self.parts, env_factory)

    def _before_collection(self, frames: int) -> None:
        """β of the batch collected after ``frames`` frames, into the behaviour policy (and, lagged, its worker copy).

        Before a segment starts too: its collector runs the policy once at
        construction, whose coins must not depend on the β of the update
        before (which a resumed run never set).
        """
        self.behaviour.beta = beta_at(self.cfg.imitation, frames, self.cfg.trainer.total_frames)
        self.collection.policy_changed()  # (policy_lag=1: the buffer reaches the copy with the weights; local: nothing)

    def train_step(self) -> dict[str, float]:
        """One update (β, collect, callbacks, cross-entropy epochs); returns its scalars."""
        batch, timing = self._take_batch()
        frames = batch.numel()
        t_learner, t_expert = (float(batch.get(key).sum()) for key in (LEARNER_SECONDS, EXPERT_SECONDS))
        scalars = dagger_statistics(batch, beta_at(self.cfg.imitation, self.frames, self.cfg.trainer.total_frames))
        t1 = time.perf_counter()
        scalars.update(self.ppo_update(batch))  # the loss is the imitation loss: epochs over sequence minibatches
        t_update = time.perf_counter() - t1
        t2 = time.perf_counter()
        self.collection.sync_weights()  # (policy_lag=1: the new weights reach the copy before its next collection)
        t_sync = time.perf_counter() - t2 + timing["prefetch"]
        scalars.update(batch_statistics(batch))
        del batch  # (its memory is free before the cap looks at RSS)
        self._count_update(scalars, frames)
        total = time.perf_counter() - timing["t0"]
        t_collect = timing["collect"]
        scalars.update({
            "time/env_s": t_collect - t_learner - t_expert, "time/policy_forward_s": t_learner,
            "time/expert_s": t_expert, "time/update_s": t_update, "time/weight_sync_s": t_sync,
            "time/collect_wait_s": timing["wait"], "fps/total": frames / total, "fps/collect": frames / t_collect,
            "train/policy_lag": float(timing["lag"]), "episode/total": float(self.episodes),
        })
        return scalars


def train(cfg: TrainConfig, run_dir: str | Path, *, env_factory: EnvFactory | None = None,
          callbacks: Sequence[BatchCallback] = ()) -> dict:
    """Builds a :class:`DAggerTrainer` and runs it; returns the summary."""
    return DAggerTrainer(cfg, run_dir, env_factory=env_factory, callbacks=callbacks).train()


"""The ``imitation`` section of a training run: DAgger from the A* oracle (``algorithm=dagger``).

Read only when ``algorithm=dagger`` (:mod:`falcon.trainer.imitation`); the
learner's network, batch shape, optimizer and schedule are the ``model`` and
``trainer`` sections' (``rollout_length``, ``ppo_epochs`` passes of
``num_minibatches`` minibatches over each batch, ``lr``, ``max_grad_norm``,
``total_frames``, ``checkpoint_every``); the keys of PPO's objective
(``gamma``, ``gae_lambda``, ``clip_epsilon``, the coefficients) are not read.

The expert STOPs once the geodesic distance is below the success distance
minus ``expert_stop_margin``: a learner that copies its STOP a few
centimetres early still stops inside the success radius.

β, the share of the steps the expert acts, falls linearly from ``beta_start``
to ``beta_end`` over the first ``beta_decay_share`` of ``trainer.total_frames``
and stays at ``beta_end`` after:

>>> beta_at(ImitationConfig(), frames=0, total_frames=1000), beta_at(ImitationConfig(), 250, 1000)
(1.0, 0.5)
>>> beta_at(ImitationConfig(), frames=900, total_frames=1000)
0.0
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from falcon.errors import FalconInputError
from falcon.sim.config import SimConfig


@dataclass
class ImitationConfig:
    """DAgger (falcon/trainer/imitation.py): who acts at each collected step (β, the expert's share)."""

    beta_start: float = 1.0  # share of the steps the A* expert acts (else the learner's sampled action) at frame 0
    beta_end: float = 0.0  # share after the decay
    beta_decay_share: float = 0.5  # share of trainer.total_frames over which β goes linearly from beta_start to beta_end
    expert_stop_margin: float = 0.0  # m; the expert STOPs this far inside the success distance (its STOP labels too)


def beta_at(cfg: ImitationConfig, frames: int, total_frames: int) -> float:
    """β for a batch collected after ``frames`` frames of a ``total_frames`` run."""
    decay = cfg.beta_decay_share * total_frames
    progress = 1.0 if decay <= 0 else min(1.0, frames / decay)
    return float(cfg.beta_start + (cfg.beta_end - cfg.beta_start) * progress)


def _bad(key: str, value: Any, accepted: str) -> FalconInputError:
    return FalconInputError(f"invalid value {value!r}; accepted: {accepted}", path="training config", field=key)


def _share(key: str, value: Any) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not 0.0 <= value <= 1.0:
        raise _bad(key, value, "a number in [0.0, 1.0]")


def validate_imitation(cfg) -> None:
    """Checks a ``TrainConfig``'s ``imitation`` section and what DAgger needs of the others (``algorithm=dagger`` only).

    (Called by :func:`falcon.trainer.config.validate_config`, which this module cannot import back.)
    """
    if cfg.algorithm != "dagger":
        return
    i = cfg.imitation
    for key in ("beta_start", "beta_end", "beta_decay_share"):
        _share(f"imitation.{key}", getattr(i, key))
    success = SimConfig.success_distance
    margin = i.expert_stop_margin
    if not isinstance(margin, (int, float)) or isinstance(margin, bool) or not 0.0 <= margin < success:
        raise _bad("imitation.expert_stop_margin", margin, f"metres in [0, {success}) (the success distance)")
    # the expert is built on the trainer's own env (its maps) and steps beside the learner: in this process, or
    # with policy_lag=1 in the one collection process (falcon/trainer/imitation_policy.py)
    if cfg.collector.backend != "local":
        raise _bad("collector.backend", cfg.collector.backend, "local with algorithm=dagger (the A* expert steps "
                   "beside the learner, in this process or with trainer.policy_lag=1 in one collection process)")
    if list(cfg.aux.heads):
        raise _bad("aux.heads", list(cfg.aux.heads), "[] with algorithm=dagger (the loss is the expert's actions only)")

"""The behaviour policy of DAgger: the learner and the A* expert at every step, one of them acting.

:class:`DAggerPolicy` is the module the torchrl ``Collector`` steps. Each
step it runs

1. the learner (trunk + sampling actor head: ``LATENT``, ``LOGITS``, a sampled
   ``ACTION``, the next recurrent state), always, so the hidden states stored
   in the batch are the learner's own and the loss can replay whole sequences;
2. the expert (:class:`~falcon.baselines.astar.AStarPolicy`, reading the
   privileged pose, goal, scene and geodesic distance; it replans from wherever
   the robot is, so it labels any visited state), whose action is written to
   :data:`~falcon.losses.imitation.EXPERT_ACTION`;
3. the mixing, per step: with probability :attr:`beta` (torch's RNG) the
   expert's action is the one executed, else the learner's sample;
   :data:`EXPERT_ACTED` records which (``ACTION_LOG_PROB`` stays the learner's
   sample's, whichever acted: nothing reads it).

The expert's stuck detector (a FORWARD that did not move) is told the action
that was executed, not the one it proposed, so the learner's turns do not
read as slides along a wall.

The module travels whole to a collection worker (``trainer.policy_lag=1``:
the expert steps there, beside the learner's copy): β is a buffer, so the
weight sync that carries the learner's weights carries it too, and each
step's seconds in the learner and in the expert are written into the batch
(:data:`LEARNER_SECONDS`, :data:`EXPERT_SECONDS`), so the trainer reads them
wherever the step ran.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential

from falcon import keys
from falcon.baselines.astar import WaypointFollower
from falcon.errors import FalconInputError
from falcon.losses.imitation import EXPERT_ACTION

#: (B,) bool, True where the expert's action was executed at this step
EXPERT_ACTED = "expert_acted"
#: (B,) float64, the step's seconds in the learner over the B rows (a batch's sum is its learner time)
LEARNER_SECONDS = "dagger_learner_seconds"
#: (B,) float64, the step's seconds in the expert over the B rows (a batch's sum is its expert time)
EXPERT_SECONDS = "dagger_expert_seconds"


class DAggerPolicy(TensorDictModuleBase):
    """Learner + expert, the executed action the expert's with probability ``beta`` (see the module docstring).

    Args:
        net: the learner's :class:`~falcon.modules.actor_critic.PolicyModules`.
        expert: the oracle (an :class:`~falcon.baselines.astar.AStarPolicy` built on the same env).
        beta: the expert's share of the steps, in [0, 1]; the trainer sets it before each batch.
    """

    def __init__(self, net, expert: WaypointFollower, beta: float = 1.0):
        super().__init__()
        self.learner = TensorDictSequential(net.trunk, net.actor_head_probabilistic)
        self.expert = expert
        # a buffer (float64: the schedule's value exactly), so the weight sync carries it to a worker's copy
        self.register_buffer("beta_share", torch.zeros((), dtype=torch.float64))
        self.beta = beta
        self.in_keys = list(dict.fromkeys([*self.learner.in_keys, *expert.in_keys]))
        self.out_keys = list(dict.fromkeys([*self.learner.out_keys, EXPERT_ACTION, EXPERT_ACTED, LEARNER_SECONDS,
                                            EXPERT_SECONDS]))

    @property
    def beta(self) -> float:
        """The expert's share of the steps, in [0, 1]."""
        return float(self.beta_share)

    @beta.setter
    def beta(self, value: float) -> None:
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not 0.0 <= value <= 1.0:
            raise FalconInputError(f"invalid value {value!r}; accepted: a number in [0.0, 1.0]", field="beta")
        self.beta_share.fill_(float(value))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        t0 = time.perf_counter()
        self.learner(tensordict)
        learned = tensordict.get(keys.ACTION)
        t1 = time.perf_counter()
        self.expert(tensordict)  # (overwrites ACTION with its own)
        expert = tensordict.get(keys.ACTION).to(learned.dtype)
        beta = self.beta
        if beta >= 1.0:
            acted = torch.ones_like(expert, dtype=torch.bool)
        elif beta <= 0.0:
            acted = torch.zeros_like(expert, dtype=torch.bool)
        else:
            acted = torch.rand(expert.shape, device=expert.device) < beta
        action = torch.where(acted, expert, learned)
        # a copy: the expert edits its array in place (reset rows), which must not reach the batch's actions
        self.expert.last_action = action.detach().cpu().numpy().reshape(-1).astype(np.int64, copy=True)
        tensordict.set(EXPERT_ACTION, expert)
        tensordict.set(EXPERT_ACTED, acted)
        tensordict.set(keys.ACTION, action)
        rows = max(1, expert.numel())
        tensordict.set(LEARNER_SECONDS, torch.full(expert.shape, (t1 - t0) / rows, dtype=torch.float64, device=expert.device))
        tensordict.set(EXPERT_SECONDS, torch.full(expert.shape, (time.perf_counter() - t1) / rows,
                                                   dtype=torch.float64, device=expert.device))
        return tensordict

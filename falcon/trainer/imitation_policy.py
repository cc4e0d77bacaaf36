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
        self.beta = beta
        self.in_keys = list(dict.fromkeys([*self.learner.in_keys, *expert.in_keys]))
        self.out_keys = list(dict.fromkeys([*self.learner.out_keys, EXPERT_ACTION, EXPERT_ACTED]))
        self.learner_seconds = self.expert_seconds = 0.0

    @property
    def beta(self) -> float:
        """The expert's share of the steps, in [0, 1]."""
        return self._beta

    @beta.setter
    def beta(self, value: float) -> None:
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not 0.0 <= value <= 1.0:
            raise FalconInputError(f"invalid value {value!r}; accepted: a number in [0.0, 1.0]", field="beta")
        self._beta = float(value)

    def take_seconds(self) -> tuple[float, float]:
        """Seconds spent in the learner and in the expert since the last call."""
        out = (self.learner_seconds, self.expert_seconds)
        self.learner_seconds = self.expert_seconds = 0.0
        return out

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        t0 = time.perf_counter()
        self.learner(tensordict)
        learned = tensordict.get(keys.ACTION)
        t1 = time.perf_counter()
        self.expert(tensordict)  # (overwrites ACTION with its own)
        expert = tensordict.get(keys.ACTION).to(learned.dtype)
        if self._beta >= 1.0:
            acted = torch.ones_like(expert, dtype=torch.bool)
        elif self._beta <= 0.0:
            acted = torch.zeros_like(expert, dtype=torch.bool)
        else:
            acted = torch.rand(expert.shape, device=expert.device) < self._beta
        action = torch.where(acted, expert, learned)
        # a copy: the expert edits its array in place (reset rows), which must not reach the batch's actions
        self.expert.last_action = action.detach().cpu().numpy().reshape(-1).astype(np.int64, copy=True)
        tensordict.set(EXPERT_ACTION, expert)
        tensordict.set(EXPERT_ACTED, acted)
        tensordict.set(keys.ACTION, action)
        self.learner_seconds += t1 - t0
        self.expert_seconds += time.perf_counter() - t1
        return tensordict

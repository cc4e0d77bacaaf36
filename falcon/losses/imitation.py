"""Behaviour cloning on the expert's labels: cross-entropy of the learner's logits at the states it visited.

DAgger (:mod:`falcon.trainer.imitation`) stores, at every collected step, the
action the expert would take there (:data:`EXPERT_ACTION`), whoever acted.
The loss runs the shared trunk once over whole ``(B, T)`` sequences in
recurrent mode (each sequence from the hidden state stored at its first step,
restarting at every ``is_init``, as the PPO loss does), the actor head on its
latent, and returns the mean over the steps of ``-log softmax(logits)[expert
action]``. The critic head is not used (an RL fine-tuning that loads the
policy resets it anyway).

Examples:
    >>> from torchrl.data import Bounded, Categorical, Composite, Unbounded
    >>> from falcon.modules.actor_critic import build_policy
    >>> obs = Composite(depth=Bounded(0, 1, (1, 16, 16)), pointgoal=Unbounded((3,)), prev_action=Categorical(5))
    >>> net = build_policy(obs, Categorical(4), "tiny", hidden_size=16)
    >>> sorted(ImitationLoss(net.trunk, net.actor_head).out_keys)
    ['accuracy', 'entropy', 'loss_imitation']
"""

from __future__ import annotations

import dataclasses

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.modules import set_recurrent_mode
from torchrl.objectives import LossModule

from falcon import keys
from falcon.errors import FalconInputError

#: (B,) int64, the expert's action at this step's state (written at collection, whoever acted)
EXPERT_ACTION = "expert_action"


class ImitationLoss(LossModule):
    """``loss_imitation``: mean cross-entropy of the actor's logits on the expert's action, over every step.

    Args:
        trunk: observations (+ ``is_init`` and recurrent state) -> ``keys.LATENT``; run in recurrent mode.
        actor_head: ``keys.LATENT`` -> ``keys.LOGITS``.

    Returns ``loss_imitation`` and the detached ``accuracy`` (share of steps
    whose argmax is the expert's action) and ``entropy`` (of the learner's
    action distribution, mean over steps). Steps marked False in
    ``("collector", "mask")`` (padding), when present, are left out.
    """

    @dataclasses.dataclass
    class _AcceptedKeys:
        """Tensordict keys the loss reads (remap with ``set_keys``)."""

        expert_action: NestedKey = EXPERT_ACTION  # (B, T) int64 label
        logits: NestedKey = keys.LOGITS  # (B, T, A) written by the actor head
        mask: NestedKey = ("collector", "mask")  # (B, T) bool, False on padded steps (optional)

    default_keys = _AcceptedKeys

    def __init__(self, trunk: TensorDictModuleBase, actor_head: TensorDictModuleBase) -> None:
        super().__init__()
        self.trunk = trunk
        self.actor_head = actor_head

    def set_keys(self, **kwargs: NestedKey) -> None:
        """Remap tensordict keys (``None`` restores the default); unknown names raise :class:`FalconInputError`."""
        fields = sorted(f.name for f in dataclasses.fields(self._AcceptedKeys))
        unknown = sorted(set(kwargs) - set(fields))
        if unknown:
            raise FalconInputError(f"ImitationLoss.set_keys: unknown key name(s) {unknown}; accepted: {fields}",
                                   field=unknown[0])
        super().set_keys(**kwargs)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass  # no value estimator behind a supervised loss

    @property
    def in_keys(self) -> list:
        return list(dict.fromkeys([*self.trunk.in_keys, self.tensor_keys.expert_action]))

    @property
    def out_keys(self) -> list[str]:
        return ["loss_imitation", "accuracy", "entropy"]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        label = tensordict.get(self.tensor_keys.expert_action, None)
        if label is None:
            raise KeyError(f"ImitationLoss needs the expert's action {self.tensor_keys.expert_action!r} in the data "
                           "(written at collection by falcon.trainer.imitation_policy.DAggerPolicy)")
        td = tensordict.clone(False)  # shallow: the caller's data keeps its (detached) latent
        with set_recurrent_mode(True):
            self.trunk(td)
        self.actor_head(td)
        logits = td.get(self.tensor_keys.logits)
        label = label.reshape(logits.shape[:-1]).long()
        log_p = torch.log_softmax(logits, dim=-1)
        nll = -log_p.gather(-1, label.unsqueeze(-1)).squeeze(-1)
        entropy = -(log_p.exp() * log_p).sum(-1)
        correct = (logits.argmax(-1) == label).float()
        mask = tensordict.get(self.tensor_keys.mask, None)
        if mask is None:
            mean = torch.mean
        else:
            weight = mask.reshape(nll.shape).float()

            def mean(x: torch.Tensor) -> torch.Tensor:
                return (x * weight).sum() / weight.sum().clamp_min(1.0)

        return TensorDict({"loss_imitation": mean(nll), "accuracy": mean(correct).detach(),
                           "entropy": mean(entropy).detach()}, batch_size=[])

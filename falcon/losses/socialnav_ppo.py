"""The training loss: clipped PPO + β_aux × auxiliary losses, with the shared trunk run once (SPEC §6, §7).

``L_total = β_main·L_PPO + β_aux·Σ L_aux``. A plain
:class:`~torchrl.objectives.ClipPPOLoss` over a policy operator (trunk + actor
head) and a value operator (trunk + critic head) runs the trunk twice per
minibatch, and the auxiliary heads would need a third pass. Here the trunk
(encoders + LSTM) runs once on the whole ``(B, T)`` sequences in recurrent
mode, writes ``keys.LATENT`` and ``ClipPPOLoss`` is built on the head-only
actor and critic, which read that latent; the auxiliary heads read the same
latent. The latent is not detached, so the gradients of the PPO objective,
the value loss and every auxiliary loss all reach the trunk, and the values
equal those of a ``ClipPPOLoss`` over the full operators (tested).

The advantage and value target must already be in the data (GAE is the
trainer's business: ``GAE.for_recurrent`` on the full value operator).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.modules import set_recurrent_mode
from torchrl.objectives import ClipPPOLoss, LossModule

from falcon.auxiliary.config import AuxConfig
from falcon.errors import FalconInputError
from falcon.losses.aux_common import AuxLoss


#: value-loss forms (``trainer.value_loss``): name -> what it computes
VALUE_LOSSES = {
    "clipped_mse": "critic_coeff x 1/2 max((V - R)^2, (V_clip - R)^2), V_clip = V_old + clip(V - V_old, +-clip_epsilon) "
                   "(habitat-baselines' PPO, use_clipped_value_loss, the release's)",
    "smooth_l1": "critic_coeff x smooth_l1(V, R), no clipping (torchrl's ClipPPOLoss default)",
}


@dataclass(frozen=True)
class PPOCoefficients:
    """The PPO loss's defaults, declared once (``TrainerConfig``'s ``trainer.*`` fields take theirs from here)."""

    beta_main: float = 1.0  # β_main, weight of the PPO loss in L_total
    clip_epsilon: float = 0.2  # PPO ratio clip
    critic_coeff: float = 0.5  # value-loss coefficient
    entropy_coeff: float = 0.01  # entropy-bonus coefficient
    normalize_advantage: bool = False  # the release does not normalise advantages
    value_loss: str = "clipped_mse"  # the release's (habitat-baselines' PPO): VALUE_LOSSES


class SocialNavLoss(LossModule):
    """Clipped PPO on a shared recurrent trunk, plus auxiliary heads and their losses.

    Args:
        trunk: tensordict module, observations (+ ``is_init`` and recurrent
            state) -> ``keys.LATENT``; run once per call in recurrent mode.
        actor_head_probabilistic: the actor head alone as a
            ``ProbabilisticActor`` (``LATENT`` -> logits -> distribution, log-prob
            key ``keys.ACTION_LOG_PROB``).
        critic_head: ``LATENT`` -> ``keys.STATE_VALUE``.
        aux: ``{name: (head, loss)}``; each head reads ``LATENT`` (and
            privileged inputs it is allowed, e.g. N, P) and writes the
            ``keys.AUX_*`` entry its loss reads. The heads' parameters belong to
            this loss module (the optimizer sees them), not to the policy.
        beta_main: weight of the PPO terms (SPEC §6: 1.0).
        beta_aux: weight of every auxiliary term (default: ``aux.beta_aux``, SPEC §6).
        clip_epsilon, critic_coeff, entropy_coeff, normalize_advantage: PPO
            settings (SPEC §7: 0.2, 0.5, 0.01, False).
        value_loss: ``"clipped_mse"`` (the release's: habitat-baselines' PPO
            value loss, ``critic_coeff · ½ · max((V−R)², (V_clip−R)²)`` with the
            value clipped around the behaviour's value ``keys.STATE_VALUE`` at
            ``clip_epsilon``; the ½ is why ClipPPOLoss gets ``critic_coeff / 2``
            on its l2 loss) or ``"smooth_l1"`` (torchrl's default, unclipped).
        **ppo_kwargs: passed to :class:`~torchrl.objectives.ClipPPOLoss`
            (the value loss's own options come from ``value_loss``).

    Returns a tensordict of ``loss_objective``, ``loss_critic``,
    ``loss_entropy`` (each × β_main), ``loss_aux_<name>`` (each × β_aux) — the
    trainer sums every ``loss_*`` — and detached diagnostics: PPO's
    (``entropy``, ``clip_fraction``, ``kl_approx``, ``ESS``,
    ``explained_variance``, ...) and the aux metrics ``aux_<name>_<metric>``.

    Keys: ``set_keys`` accepts ClipPPOLoss's key names (``advantage``,
    ``value_target``, ``value``, ``sample_log_prob``, ``action``, ...).

    Examples:
        >>> import torch
        >>> from torchrl.data import Bounded, Categorical, Composite, Unbounded
        >>> from falcon.modules.actor_critic import build_policy
        >>> from falcon.modules.aux_heads import build_aux_heads
        >>> from falcon.losses.aux_spm import CountLoss
        >>> obs = Composite(depth=Bounded(0, 1, (1, 16, 16)), pointgoal=Unbounded((3,)), prev_action=Categorical(5))
        >>> net = build_policy(obs, Categorical(4), "tiny", hidden_size=16)
        >>> heads = build_aux_heads(["count"], latent_size=16, hidden_size=8, num_heads=2)
        >>> loss = SocialNavLoss(net.trunk, net.actor_head_probabilistic, net.critic_head,
        ...                      aux={"count": (heads["count"], CountLoss())})
        >>> sorted(k for k in loss.out_keys if k.startswith("loss_"))
        ['loss_aux_count', 'loss_critic', 'loss_entropy', 'loss_objective']
    """

    # the key names are ClipPPOLoss's; the instance shares the inner loss's key set
    _AcceptedKeys = ClipPPOLoss._AcceptedKeys
    default_keys = ClipPPOLoss._AcceptedKeys

    def __init__(
        self,
        trunk: TensorDictModuleBase,
        actor_head_probabilistic: TensorDictModuleBase,
        critic_head: TensorDictModuleBase,
        aux: Mapping[str, tuple[TensorDictModuleBase, LossModule]] | None = None,
        beta_main: float = PPOCoefficients.beta_main,
        beta_aux: float = AuxConfig.beta_aux,
        clip_epsilon: float = PPOCoefficients.clip_epsilon,
        critic_coeff: float = PPOCoefficients.critic_coeff,
        entropy_coeff: float = PPOCoefficients.entropy_coeff,
        normalize_advantage: bool = PPOCoefficients.normalize_advantage,
        value_loss: str = PPOCoefficients.value_loss,
        **ppo_kwargs,
    ) -> None:
        super().__init__()
        if value_loss not in VALUE_LOSSES:
            raise FalconInputError(f"invalid value {value_loss!r}; accepted: " + " | ".join(VALUE_LOSSES),
                                   field="loss.value_loss")
        taken = sorted({"loss_critic_type", "clip_value"} & set(ppo_kwargs))
        if taken:
            raise FalconInputError(f"{taken} come from value_loss ({' | '.join(VALUE_LOSSES)}), not ppo_kwargs",
                                   field="loss.ppo_kwargs")
        if value_loss == "clipped_mse":
            critic = {"loss_critic_type": "l2", "clip_value": float(clip_epsilon), "critic_coeff": critic_coeff / 2}
        else:
            critic = {"loss_critic_type": "smooth_l1", "critic_coeff": critic_coeff}
        for field, value in (("beta_main", beta_main), ("beta_aux", beta_aux)):
            if not isinstance(value, (int, float)) or not value >= 0 or value == float("inf"):
                raise FalconInputError(f"invalid value {value!r}; accepted: a finite number >= 0", field=f"loss.{field}")
        self.beta_main = float(beta_main)
        self.beta_aux = float(beta_aux)
        self.trunk = trunk
        # functional=False: the loss uses the very head modules of the policy (no parameter copies).
        self.ppo = ClipPPOLoss(
            actor_head_probabilistic,
            critic_head,
            clip_epsilon=clip_epsilon,
            entropy_coeff=entropy_coeff,
            normalize_advantage=normalize_advantage,
            functional=False,
            **critic,
            **ppo_kwargs,
        )
        # One key set, shared with the inner PPO loss so set_keys reaches it.
        self._tensor_keys = self.ppo.tensor_keys
        self.aux_heads = nn.ModuleDict()
        self.aux_losses = nn.ModuleDict()
        seen: dict[str, str] = {}
        for name, entry in (aux or {}).items():
            if not (isinstance(entry, (tuple, list)) and len(entry) == 2):
                raise FalconInputError(f"expected a (head, loss) pair, got {type(entry).__name__}", field=f"aux.{name}")
            head, loss = entry
            if not isinstance(head, nn.Module) or not isinstance(loss, LossModule):
                raise FalconInputError(
                    f"expected (nn.Module head, LossModule loss), got ({type(head).__name__}, {type(loss).__name__})",
                    field=f"aux.{name}",
                )
            loss_key = loss.loss_key if isinstance(loss, AuxLoss) else f"loss_aux_{name}"
            if loss_key in seen:
                raise FalconInputError(f"{loss_key} is produced by both {seen[loss_key]!r} and {name!r}", field=f"aux.{name}")
            seen[loss_key] = name
            self.aux_heads[name] = head
            self.aux_losses[name] = loss
        self._aux_loss_keys = [k for k in seen]

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        self.ppo._forward_value_estimator_keys(**kwargs)

    @property
    def in_keys(self) -> list:
        keys = list(self.trunk.in_keys)
        keys += [self.tensor_keys.action, self.tensor_keys.sample_log_prob, self.tensor_keys.advantage, self.tensor_keys.value_target]
        for name, head in self.aux_heads.items():
            keys += [k for k in getattr(head, "in_keys", []) if k not in self.trunk.out_keys]
            keys += [k for k in getattr(self.aux_losses[name], "in_keys", []) if k not in getattr(head, "out_keys", [])]
        return list(dict.fromkeys(keys))

    @property
    def out_keys(self) -> list[str]:
        return list(self.ppo.out_keys) + ["explained_variance"] + self._aux_loss_keys

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        missing = [k for k in (self.tensor_keys.advantage, self.tensor_keys.value_target) if k not in tensordict.keys(True)]
        if missing:
            raise KeyError(
                f"SocialNavLoss needs {missing} in the data: compute them first, e.g. with "
                "GAE.for_recurrent(gamma, lmbda, value_network=<trunk + critic head>) "
                "(the head-only critic cannot bootstrap from 'next' by itself)"
            )
        td = tensordict.clone(False)  # shallow: the caller's data keeps its (detached) latent
        with set_recurrent_mode(True):
            self.trunk(td)
        out: dict[str, torch.Tensor] = {}
        for key, value in self.ppo(td).items():
            out[key] = self.beta_main * value if key.startswith("loss_") else value.detach()
        for name, head in self.aux_heads.items():
            head(td)
            for key, value in self.aux_losses[name](td).items():
                out[key] = self.beta_aux * value if key.startswith("loss_") else value.detach()
        return TensorDict(out, batch_size=[])

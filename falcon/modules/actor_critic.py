"""Actor and critic heads on the trunk's latent, and the policy assembled from env specs.

:func:`build_policy` reads every size it needs from the env's specs (the
sensors present: depth ``(C, h, w)`` and / or lidar ``(C, N)``, point-goal
width, number of previous-action values, number of actions) and the rest from a
:class:`~falcon.modules.variants.PolicyVariant`:

>>> import torch
>>> from torchrl.data import Bounded, Categorical, Composite, Unbounded
>>> obs = Composite(depth=Bounded(0, 1, (1, 64, 64)), pointgoal=Unbounded((3,)), prev_action=Categorical(5))
>>> net = build_policy(obs, Categorical(4), "tiny")
>>> td = obs.rand((2,)).set("is_init", torch.ones(2, 1, dtype=torch.bool))
>>> net.policy(td)["action"].shape, td["action_log_prob"].shape, td["logits"].shape
(torch.Size([2]), torch.Size([2]), torch.Size([2, 4]))
>>> lidar_only = Composite(lidar=Bounded(0, 1, (1, 360)), pointgoal=Unbounded((3,)), prev_action=Categorical(5))
>>> build_policy(lidar_only, Categorical(4), "tiny").sensors
('lidar',)

The returned :class:`PolicyModules` holds:

- ``trunk`` (:class:`~falcon.modules.recurrent_core.RecurrentTrunk`): observations -> ``LATENT``;
- ``actor_head``: ``LATENT`` -> ``LOGITS``; ``critic_head``: ``LATENT`` -> ``STATE_VALUE`` ``(B, 1)``;
- ``actor_head_probabilistic``: the actor head alone as a ``ProbabilisticActor``
  (Categorical; samples ``ACTION``, writes ``ACTION_LOG_PROB``), for a loss that
  has already run the trunk;
- ``policy``: trunk + actor head + sampling, for collectors;
- ``value``: trunk + critic head (e.g. for GAE);
- ``primer`` (and :meth:`PolicyModules.make_primer`): the recurrent-state primer for the env.

The networks' parameters live once, in ``PolicyModules.network`` (an
``nn.ModuleDict`` of trunk, actor head and critic head): use its
``state_dict`` for checkpoints. Auxiliary heads are separate modules
(``spm_heads.py``, ``proximity_heads.py``), so a policy checkpoint loads
without them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import Bounded
from torchrl.data import Categorical as CategoricalSpec
from torchrl.data import Composite, OneHot
from torchrl.modules import NormalParamExtractor, OneHotCategorical, ProbabilisticActor, TanhNormal, ValueOperator

from falcon import keys
from falcon.errors import FalconInputError
from falcon.modules.recurrent_core import RecurrentTrunk
from falcon.modules.variants import PolicyVariant, get_variant

__all__ = ["PolicyModules", "build_policy", "make_actor_head", "make_critic_head", "make_velocity_actor_head",
           "spec_action", "spec_sensors", "specs_to_sizes"]

#: the action types a policy is built for: discrete (Categorical logits) | velocity (TanhNormal over [low, high])
ACTIONS = ("discrete", "velocity")


def make_actor_head(hidden_size: int, num_actions: int) -> TensorDictModule:
    """``LATENT -> LOGITS``: one Linear, orthogonal init with gain 0.01 (near-uniform start, as habitat-baselines)."""
    linear = nn.Linear(hidden_size, num_actions)
    nn.init.orthogonal_(linear.weight, gain=0.01)
    nn.init.zeros_(linear.bias)
    return TensorDictModule(linear, in_keys=[keys.LATENT], out_keys=[keys.LOGITS])


def make_velocity_actor_head(hidden_size: int, action_dim: int) -> TensorDictModule:
    """``LATENT -> (LOC, SCALE)`` of a TanhNormal: one Linear (orthogonal, gain 0.01) and torchrl's NormalParamExtractor.

    At initialisation loc is ~0 and scale ~1 (its biased softplus), so the first
    commands spread over the whole box, as the discrete head's near-uniform start.
    """
    linear = nn.Linear(hidden_size, 2 * action_dim)
    nn.init.orthogonal_(linear.weight, gain=0.01)
    nn.init.zeros_(linear.bias)
    return TensorDictModule(nn.Sequential(linear, NormalParamExtractor()), in_keys=[keys.LATENT],
                            out_keys=[keys.LOC, keys.SCALE])


def make_critic_head(hidden_size: int) -> ValueOperator:
    """``LATENT -> STATE_VALUE`` ``(B, 1)``: one Linear, orthogonal init."""
    linear = nn.Linear(hidden_size, 1)
    nn.init.orthogonal_(linear.weight)
    nn.init.zeros_(linear.bias)
    return ValueOperator(linear, in_keys=[keys.LATENT], out_keys=[keys.STATE_VALUE])


def _leaf(spec: Composite, key, name: str):
    if key not in spec.keys(include_nested=True):
        raise FalconInputError(
            f"missing key {key!r}; the policy needs {list(keys.OBSERVATION_KEYS)}", field=f"{name}.{key}"
        )
    return spec[key]


def spec_sensors(observation_spec: Composite) -> tuple[str, ...]:
    """The sensor keys an observation spec holds, in the order of :data:`falcon.keys.SENSOR_KEYS`."""
    present = set(observation_spec.keys())
    return tuple(k for k in keys.SENSOR_KEYS if k in present)


def _action_leaf(action_spec):
    return _leaf(action_spec, keys.ACTION, "action_spec") if isinstance(action_spec, Composite) else action_spec


def spec_action(action_spec) -> str:
    """The action type of an env's action spec: ``discrete`` (Categorical / OneHot) or ``velocity`` (Bounded float)."""
    spec = _action_leaf(action_spec)
    if isinstance(spec, (CategoricalSpec, OneHot)):
        return "discrete"
    if isinstance(spec, Bounded) and spec.dtype.is_floating_point:
        return "velocity"
    raise FalconInputError(f"expected a Categorical or OneHot spec (env.action=discrete) or a float Bounded spec "
                           f"(env.action=velocity), got {type(spec).__name__}", field=f"action_spec.{keys.ACTION}")


def _bounds(spec: Bounded) -> tuple[torch.Tensor, torch.Tensor]:
    """The (dim,) low and high of a Bounded spec that may carry batch dims (every sub-env has the same box)."""
    dim = int(spec.shape[-1])
    return (spec.space.low.reshape(-1, dim)[0].detach().clone().float(),
            spec.space.high.reshape(-1, dim)[0].detach().clone().float())


def specs_to_sizes(observation_spec: Composite, action_spec) -> dict:
    """Sizes the networks need, read from the env's specs (batch dims ignored).

    Returns ``depth_shape`` ``(C, h, w)`` and ``lidar_shape`` ``(C, N)`` (None
    for a sensor the env lacks; at least one is present), ``goal_dim``,
    ``action`` (:func:`spec_action`) and, for discrete actions,
    ``num_prev_actions``, ``num_actions`` and ``one_hot`` (True for a ``OneHot``
    action spec); for velocity, ``action_dim`` and the box ``action_low`` /
    ``action_high`` (``num_actions`` is then the action's width).
    """
    if not isinstance(observation_spec, Composite):
        raise FalconInputError(f"expected a Composite spec, got {type(observation_spec).__name__}", field="observation_spec")
    sensors = spec_sensors(observation_spec)
    if not sensors:
        raise FalconInputError(f"missing key {keys.DEPTH!r} or {keys.LIDAR!r}; the policy needs at least one sensor "
                               f"(env.sensors) besides {keys.POINTGOAL!r} and {keys.PREV_ACTION!r}",
                               field=f"observation_spec.{keys.DEPTH}")
    depth = observation_spec[keys.DEPTH] if keys.DEPTH in sensors else None
    lidar = observation_spec[keys.LIDAR] if keys.LIDAR in sensors else None
    goal = _leaf(observation_spec, keys.POINTGOAL, "observation_spec")
    prev = _leaf(observation_spec, keys.PREV_ACTION, "observation_spec")
    if depth is not None and depth.ndim < 3:
        raise FalconInputError(f"expected (C, h, w), got shape {tuple(depth.shape)}", field=f"observation_spec.{keys.DEPTH}")
    if lidar is not None and lidar.ndim < 2:
        raise FalconInputError(f"expected (C, N), got shape {tuple(lidar.shape)}", field=f"observation_spec.{keys.LIDAR}")
    sizes = {
        "depth_shape": tuple(int(s) for s in depth.shape[-3:]) if depth is not None else None,
        "lidar_shape": tuple(int(s) for s in lidar.shape[-2:]) if lidar is not None else None,
        "goal_dim": int(goal.shape[-1]),
        "action": spec_action(action_spec),
    }
    spec = _action_leaf(action_spec)
    if sizes["action"] == "velocity":
        dim = int(spec.shape[-1])
        if not (prev.dtype.is_floating_point and prev.ndim >= 1 and int(prev.shape[-1]) == dim):
            raise FalconInputError(f"expected a float spec of width {dim} (the previous velocity command), got "
                                   f"{type(prev).__name__} {tuple(prev.shape)} {prev.dtype}",
                                   field=f"observation_spec.{keys.PREV_ACTION}")
        low, high = _bounds(spec)
        return {**sizes, "action_dim": dim, "num_actions": dim, "action_low": low, "action_high": high,
                "num_prev_actions": None, "one_hot": False}
    if not isinstance(prev, CategoricalSpec):
        raise FalconInputError(f"expected a Categorical spec, got {type(prev).__name__}", field=f"observation_spec.{keys.PREV_ACTION}")
    num_actions, one_hot = int(spec.space.n), isinstance(spec, OneHot)
    num_prev = int(prev.space.n)
    if num_prev != num_actions + 1:
        raise FalconInputError(
            f"prev_action takes {num_prev} values but there are {num_actions} actions; expected {num_actions + 1} "
            "(0 = episode start, else action + 1)",
            field=f"observation_spec.{keys.PREV_ACTION}",
        )
    return {**sizes, "num_prev_actions": num_prev, "num_actions": num_actions, "one_hot": one_hot}


def _probabilistic(module, sizes: dict) -> ProbabilisticActor:
    """The sampling actor over ``module``'s outputs: Categorical on logits, or TanhNormal on (loc, scale) in the box."""
    if sizes["action"] == "velocity":
        low, high = sizes["action_low"], sizes["action_high"]
        return ProbabilisticActor(
            module,
            in_keys={"loc": keys.LOC, "scale": keys.SCALE},
            out_keys=[keys.ACTION],
            spec=Bounded(low, high, shape=low.shape),
            distribution_class=TanhNormal,
            distribution_kwargs={"low": low, "high": high},
            return_log_prob=True,
            log_prob_key=keys.ACTION_LOG_PROB,
        )
    num_actions = sizes["num_actions"]
    if sizes["one_hot"]:
        dist, spec = OneHotCategorical, OneHot(num_actions)
    else:
        dist, spec = torch.distributions.Categorical, CategoricalSpec(num_actions)
    return ProbabilisticActor(
        module,
        in_keys={"logits": keys.LOGITS},
        out_keys=[keys.ACTION],
        spec=spec,
        distribution_class=dist,
        return_log_prob=True,
        log_prob_key=keys.ACTION_LOG_PROB,
    )


@dataclass
class PolicyModules:
    """The policy's networks and the tensordict operators built on them (see the module docstring)."""

    variant: PolicyVariant
    num_actions: int
    trunk: RecurrentTrunk
    actor_head: TensorDictModule
    critic_head: TensorDictModule
    actor_head_probabilistic: ProbabilisticActor
    policy: ProbabilisticActor
    value: TensorDictSequential
    primer: object
    action: str = "discrete"  # ACTIONS: what a checkpoint records (env.action)
    network: nn.ModuleDict = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.network = nn.ModuleDict({"trunk": self.trunk, "actor_head": self.actor_head, "critic_head": self.critic_head})

    @property
    def sensors(self) -> tuple[str, ...]:
        """The sensor keys the policy reads (``env.sensors`` it was built for), in the order of ``keys.SENSOR_KEYS``."""
        return self.trunk.sensors

    def make_primer(self):
        """A fresh recurrent-state primer (a transform can belong to one env only)."""
        return self.trunk.make_primer()

    def parameters(self):
        """Every trainable parameter of trunk, actor head and critic head, once."""
        return self.network.parameters()

    def state_dict(self) -> dict:
        """The policy checkpoint: trunk, actor head and critic head (no auxiliary heads)."""
        return self.network.state_dict()

    def load_state_dict(self, state_dict: dict, strict: bool = True):
        """Loads a :meth:`state_dict` (``strict`` as in ``nn.Module``)."""
        return self.network.load_state_dict(state_dict, strict=strict)

    def to(self, device) -> PolicyModules:
        """Moves every network to ``device`` (the operators share the same modules)."""
        self.network.to(device)
        return self


def build_policy(observation_spec: Composite, action_spec, variant: str | PolicyVariant = "falcon", **overrides) -> PolicyModules:
    """Builds trunk, heads and policy operators sized from the env's specs.

    Args:
        observation_spec: the env's observation spec; must hold ``depth``
            (``(.., C, h, w)``) and / or ``lidar`` (``(.., C, N)``), ``pointgoal``
            (``(.., 3)``) and ``prev_action`` (``Categorical(num_actions + 1)``).
            The encoders are those of the sensors present (concatenated when both).
        action_spec: the env's action spec (``Categorical`` or ``OneHot``, or a
            Composite holding ``action``).
        variant: a registered name (``falcon``, ``falcon_mini``, ``tiny``) or a
            :class:`PolicyVariant`.
        **overrides: :class:`PolicyVariant` fields to change, e.g. ``hidden_size=256``.
    """
    variant = get_variant(variant, **overrides)
    sizes = specs_to_sizes(observation_spec, action_spec)
    trunk = RecurrentTrunk(variant, sizes["depth_shape"], sizes["goal_dim"], sizes["num_prev_actions"],
                           lidar_shape=sizes["lidar_shape"], prev_action_dim=sizes.get("action_dim"))
    if sizes["action"] == "velocity":
        actor_head = make_velocity_actor_head(variant.hidden_size, sizes["action_dim"])
    else:
        actor_head = make_actor_head(variant.hidden_size, sizes["num_actions"])
    critic_head = make_critic_head(variant.hidden_size)
    return PolicyModules(
        variant=variant,
        num_actions=sizes["num_actions"],
        trunk=trunk,
        actor_head=actor_head,
        critic_head=critic_head,
        actor_head_probabilistic=_probabilistic(actor_head, sizes),
        policy=_probabilistic(TensorDictSequential(trunk, actor_head), sizes),
        value=TensorDictSequential(trunk, critic_head),
        primer=trunk.make_primer(),
        action=sizes["action"],
    )

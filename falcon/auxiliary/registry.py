"""The one registry of auxiliary heads: name -> head builder, loss, loss options fixed by the head's size.

Config validation (``aux.heads``), the trainer's build, the parameter counts
and the benchmarks look heads up here. Adding a head takes one file (its
module and its :class:`~falcon.losses.aux_common.AuxLoss`), one entry in
:data:`AUX_HEADS` (or :func:`register_aux_head` from your own code) and one
``conf/aux/NAME.yaml`` that lists it in ``heads``.

The keys a head reads from the data besides the trunk's latent (its
privileged inputs and its loss's targets) are not written here: they come
from the head's ``in_keys`` and the loss's ``_AcceptedKeys``
(:func:`data_keys`), and :func:`check_env_keys` checks them against the env.

>>> heads = build_aux_heads(["count", "trajectory"], latent_size=64)
>>> sorted(heads)
['count', 'trajectory']
>>> type(build_aux_loss("compass", HeadSizes(64, 6, 5, 64, 4, num_sectors=4))).__name__
'CompassLoss'
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from tensordict.utils import NestedKey, unravel_key
from torch import nn
from torchrl.objectives import LossModule

from falcon import keys
from falcon.auxiliary.config import AuxConfig
from falcon.errors import FalconInputError
from falcon.losses.aux_proximity import CompassLoss, RiskLoss
from falcon.losses.aux_spm import CountLoss, PositionLoss, TrajectoryLoss
from falcon.modules.proximity_heads import make_compass_head, make_risk_head
from falcon.modules.spm_heads import make_count_head, make_position_head, make_trajectory_head
from falcon.sim.config import SimConfig

__all__ = ["AUX_HEADS", "AUX_HEAD_NAMES", "AuxHeadSpec", "HeadSizes", "aux_head_names", "build_aux_heads",
           "build_aux_loss", "check_env_keys", "data_keys", "heads_of_family", "register_aux_head"]


@dataclass(frozen=True)
class HeadSizes:
    """What a head's shape may depend on: the trunk's width, the env's human tensors and the aux config."""

    latent_size: int  # width of the trunk's latent δ_R (the variant's hidden_size)
    max_humans: int  # M, human slots of the env's privileged tensors
    horizon: int  # H, future steps of the env's human futures
    hidden_size: int  # aux.hidden_size, LSTM / MLP width inside the head
    num_heads: int  # aux.num_heads, attention heads inside the head
    num_sectors: int = AuxConfig.num_sectors  # aux.num_sectors, compass sectors


def _no_options(sizes: HeadSizes) -> dict:
    return {}


@dataclass(frozen=True)
class AuxHeadSpec:
    """One auxiliary head: how to build it and its loss."""

    name: str  # the aux.heads entry; the loss writes loss_aux_<name> and aux_<name>_<metric>
    make_head: Callable[[HeadSizes], nn.Module]  # a TensorDictModule reading keys.LATENT (+ IS_INIT, inputs), writing its keys.AUX_* entry
    make_loss: Callable[..., LossModule]  # the loss (class), called with sized_options(sizes) updated by aux.loss_kwargs.<name>
    sized_options: Callable[[HeadSizes], dict] = field(default=_no_options)  # loss options the head's size fixes (compass: num_sectors)
    family: str = ""  # the method the head belongs to: spm (Falcon, SPEC §6) | proximity (SPEC §9) | yours


#: name -> head, in registration order (the order ``aux.heads`` is documented in)
AUX_HEADS: dict[str, AuxHeadSpec] = {}


def register_aux_head(spec: AuxHeadSpec, *, replace: bool = False) -> AuxHeadSpec:
    """Adds ``spec`` under ``spec.name`` (a Python identifier); an existing name needs ``replace=True``."""
    if not isinstance(spec.name, str) or not spec.name.isidentifier():
        raise FalconInputError(f"invalid head name {spec.name!r}; accepted: a Python identifier", field="aux.heads")
    if spec.name in AUX_HEADS and not replace:
        raise FalconInputError(f"head {spec.name!r} is registered already; pass replace=True to change it",
                               field="aux.heads")
    AUX_HEADS[spec.name] = spec
    return spec


def aux_head_names() -> tuple[str, ...]:
    """Every registered head name (registered later ones included)."""
    return tuple(AUX_HEADS)


def heads_of_family(family: str) -> tuple[str, ...]:
    """The registered heads of one method, e.g. ``heads_of_family("spm")``."""
    return tuple(name for name, spec in AUX_HEADS.items() if spec.family == family)


def _spec(name: str) -> AuxHeadSpec:
    if name not in AUX_HEADS:
        raise FalconInputError(f"unknown auxiliary head(s) {[name]}; accepted: {list(AUX_HEADS)}", field="aux.heads")
    return AUX_HEADS[name]


def build_aux_heads(
    names: Sequence[str],
    latent_size: int,
    max_humans: int = SimConfig.max_humans,
    horizon: int = SimConfig.future_horizon,
    num_sectors: int = AuxConfig.num_sectors,
    hidden_size: int | None = None,
    num_heads: int = AuxConfig.num_heads,
) -> nn.ModuleDict:
    """The named heads as an ``nn.ModuleDict`` of ``TensorDictModule``s, built in the order of ``names``.

    Args:
        names: registered head names (:func:`aux_head_names`).
        latent_size: width of the trunk's latent (the variant's ``hidden_size``).
        max_humans: M, humans per environment (count classes are 0..M).
        horizon: H, future steps predicted by the trajectory head.
        num_sectors: S, compass sectors.
        hidden_size: LSTM / MLP width inside each head; default ``min(aux.hidden_size, latent_size)``.
        num_heads: attention heads inside each head (must divide its LSTM output width).
    """
    if hidden_size is None:
        hidden_size = min(AuxConfig.hidden_size, latent_size)
    unknown = [n for n in names if n not in AUX_HEADS]
    if unknown:
        raise FalconInputError(f"unknown auxiliary head(s) {unknown}; accepted: {list(AUX_HEADS)}", field="aux.heads")
    if len(set(names)) != len(names):
        raise FalconInputError(f"heads listed twice in {list(names)}", field="aux.heads")
    if hidden_size % num_heads:
        raise FalconInputError(f"hidden_size {hidden_size} must be divisible by num_heads {num_heads}", field="aux.num_heads")
    for name, value in (("max_humans", max_humans), ("horizon", horizon), ("num_sectors", num_sectors),
                        ("latent_size", latent_size)):
        if value < 1:
            raise FalconInputError(f"must be >= 1, got {value}", field=f"aux.{name}")
    sizes = HeadSizes(latent_size, max_humans, horizon, hidden_size, num_heads, num_sectors)
    return nn.ModuleDict({name: AUX_HEADS[name].make_head(sizes) for name in names})


def build_aux_loss(name: str, sizes: HeadSizes, options: Mapping | None = None) -> LossModule:
    """The loss of head ``name``: its size-fixed options, updated by ``options`` (``aux.loss_kwargs.<name>``)."""
    spec = _spec(name)
    kwargs = {**spec.sized_options(sizes), **dict(options or {})}
    try:
        return spec.make_loss(**kwargs)
    except TypeError as err:
        raise FalconInputError(f"bad options {sorted(kwargs)} ({err})", path="training config",
                               field=f"aux.loss_kwargs.{name}") from None


def data_keys(head: nn.Module, loss: LossModule) -> list[NestedKey]:
    """Keys the pair reads from the data: the head's inputs and the loss's, less the trunk's and the head's outputs."""
    produced = {unravel_key(k) for k in (keys.LATENT, keys.IS_INIT, *getattr(head, "out_keys", []))}
    wanted = [unravel_key(k) for k in (*getattr(head, "in_keys", []), *getattr(loss, "in_keys", []))]
    return [k for k in dict.fromkeys(wanted) if k not in produced]


def check_env_keys(name: str, head: nn.Module, loss: LossModule, observation_keys) -> None:
    """Raises :class:`FalconInputError` when the env's observations lack a key head ``name`` or its loss reads."""
    available = {unravel_key(k) for k in observation_keys}
    missing = [k for k in data_keys(head, loss) if k not in available]
    if missing:
        raise FalconInputError(f"the env has no {missing} observation(s); auxiliary head {name!r} needs them",
                               field="aux.heads")


# --- the built-in heads (SPEC §6 and §9): one entry each ------------------------------------------------------
register_aux_head(AuxHeadSpec(
    "count", lambda s: make_count_head(s.latent_size, max_humans=s.max_humans, hidden_size=s.hidden_size,
                                       num_heads=s.num_heads), CountLoss, family="spm"))
register_aux_head(AuxHeadSpec(
    "position", lambda s: make_position_head(s.latent_size, max_humans=s.max_humans, hidden_size=s.hidden_size,
                                             num_heads=s.num_heads), PositionLoss, family="spm"))
register_aux_head(AuxHeadSpec(
    "trajectory", lambda s: make_trajectory_head(s.latent_size, max_humans=s.max_humans, horizon=s.horizon,
                                                 hidden_size=s.hidden_size, num_heads=s.num_heads),
    TrajectoryLoss, family="spm"))
register_aux_head(AuxHeadSpec(
    "risk", lambda s: make_risk_head(s.latent_size, hidden_size=s.hidden_size, num_heads=s.num_heads), RiskLoss,
    family="proximity"))
register_aux_head(AuxHeadSpec(
    "compass", lambda s: make_compass_head(s.latent_size, num_sectors=s.num_sectors, hidden_size=s.hidden_size,
                                           num_heads=s.num_heads),
    CompassLoss, sized_options=lambda s: {"num_sectors": s.num_sectors}, family="proximity"))

#: the built-in heads' names (a later :func:`register_aux_head` is in :func:`aux_head_names`, not here)
AUX_HEAD_NAMES: tuple[str, ...] = aux_head_names()

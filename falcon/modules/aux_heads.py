"""Registry of auxiliary heads by config name, built beside (not inside) the policy.

>>> heads = build_aux_heads(["count", "trajectory"], latent_size=64)
>>> sorted(heads)
['count', 'trajectory']

The heads are training-only modules (SPEC §6): keep their parameters in a
separate ``state_dict`` entry from the policy's, so that evaluation loads a
policy checkpoint without them.
"""

from __future__ import annotations

from collections.abc import Sequence

from torch import nn

from falcon.errors import FalconInputError
from falcon.modules.proximity_heads import make_compass_head, make_risk_head
from falcon.modules.spm_heads import make_count_head, make_position_head, make_trajectory_head

__all__ = ["AUX_HEAD_NAMES", "SPM_HEADS", "PROXIMITY_HEADS", "build_aux_heads"]

SPM_HEADS = ("count", "position", "trajectory")  # Falcon's heads (SPEC §6)
PROXIMITY_HEADS = ("risk", "compass")  # the Proximity-Aware baseline's heads (SPEC §9)
AUX_HEAD_NAMES = SPM_HEADS + PROXIMITY_HEADS


def build_aux_heads(
    names: Sequence[str],
    latent_size: int,
    max_humans: int = 6,
    horizon: int = 5,
    num_sectors: int = 8,
    hidden_size: int | None = None,
    num_heads: int = 4,
) -> nn.ModuleDict:
    """The named heads as an ``nn.ModuleDict`` of ``TensorDictModule``s.

    Args:
        names: any of :data:`AUX_HEAD_NAMES`.
        latent_size: width of the trunk's latent (the variant's ``hidden_size``).
        max_humans: M, humans per environment (count classes are 0..M).
        horizon: H, future steps predicted by the trajectory head.
        num_sectors: S, compass sectors.
        hidden_size: LSTM / MLP width inside each head; default ``min(128, latent_size)``.
        num_heads: attention heads inside each head (must divide its LSTM output width).
    """
    if hidden_size is None:
        hidden_size = min(128, latent_size)
    unknown = [n for n in names if n not in AUX_HEAD_NAMES]
    if unknown:
        raise FalconInputError(f"unknown auxiliary head(s) {unknown}; accepted: {list(AUX_HEAD_NAMES)}", field="aux.heads")
    if len(set(names)) != len(names):
        raise FalconInputError(f"heads listed twice in {list(names)}", field="aux.heads")
    if hidden_size % num_heads:
        raise FalconInputError(f"hidden_size {hidden_size} must be divisible by num_heads {num_heads}", field="aux.num_heads")
    for field, value in (("max_humans", max_humans), ("horizon", horizon), ("num_sectors", num_sectors), ("latent_size", latent_size)):
        if value < 1:
            raise FalconInputError(f"must be >= 1, got {value}", field=f"aux.{field}")
    factories = {
        "count": lambda: make_count_head(latent_size, max_humans, hidden_size, num_heads),
        "position": lambda: make_position_head(latent_size, max_humans, hidden_size, num_heads),
        "trajectory": lambda: make_trajectory_head(latent_size, max_humans, horizon, hidden_size, num_heads),
        "risk": lambda: make_risk_head(latent_size, hidden_size, num_heads),
        "compass": lambda: make_compass_head(latent_size, num_sectors, hidden_size, num_heads),
    }
    return nn.ModuleDict({name: factories[name]() for name in names})

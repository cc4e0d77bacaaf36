"""Proximity-Aware heads (SPEC §9, Cancelli et al. 2023): risk and social compass.

Same body as the SPM heads (:class:`~falcon.modules.sequence_head.EpisodeSequenceHead`:
LSTM -> causal episode-masked self-attention -> MLP) on the trunk's latent δ_R:

- risk: ``LATENT, IS_INIT -> AUX_RISK`` ``(B, T, 1)``; target ``max(1 - d_min / d_thr, 0)``;
- compass: ``LATENT, IS_INIT -> AUX_COMPASS`` ``(B, T, S)``, one proximity value per
  angular sector around the robot (S: ``aux.num_sectors``).

Outputs are unbounded (no squashing): a loss may regress them onto the
``[0, 1]`` targets with MSE or read them as logits of a sigmoid.

>>> import torch
>>> from falcon import keys
>>> from tensordict import TensorDict
>>> td = TensorDict({keys.LATENT: torch.randn(4, 16), keys.IS_INIT: torch.ones(4, 1, dtype=torch.bool)}, [4])
>>> make_compass_head(16, num_sectors=8, hidden_size=8, num_heads=2)(td)[keys.AUX_COMPASS].shape
torch.Size([4, 8])
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from falcon import keys
from falcon.auxiliary.config import AuxConfig
from falcon.modules.sequence_head import EpisodeSequenceHead

# the defaults are the aux config's (one place each)
_SECTORS, _HIDDEN, _HEADS = AuxConfig.num_sectors, AuxConfig.hidden_size, AuxConfig.num_heads

__all__ = ["RiskHead", "CompassHead", "make_risk_head", "make_compass_head"]


class RiskHead(nn.Module):
    """δ_R -> one collision-risk value per step."""

    def __init__(self, latent_size: int, hidden_size: int = _HIDDEN, num_heads: int = _HEADS):
        super().__init__()
        self.body = EpisodeSequenceHead(latent_size, 1, hidden_size, num_heads=num_heads)

    def forward(self, latent: torch.Tensor, is_init: torch.Tensor) -> torch.Tensor:
        return self.body(latent, is_init)


class CompassHead(nn.Module):
    """δ_R -> per-sector proximity around the robot (S sectors)."""

    def __init__(self, latent_size: int, num_sectors: int = _SECTORS, hidden_size: int = _HIDDEN, num_heads: int = _HEADS):
        super().__init__()
        self.num_sectors = num_sectors
        self.body = EpisodeSequenceHead(latent_size, num_sectors, hidden_size, num_heads=num_heads)

    def forward(self, latent: torch.Tensor, is_init: torch.Tensor) -> torch.Tensor:
        return self.body(latent, is_init)


def make_risk_head(latent_size: int, **sizes) -> TensorDictModule:
    """``LATENT, IS_INIT -> AUX_RISK``; ``sizes`` as :class:`RiskHead`'s."""
    return TensorDictModule(RiskHead(latent_size, **sizes), in_keys=[keys.LATENT, keys.IS_INIT], out_keys=[keys.AUX_RISK])


def make_compass_head(latent_size: int, **sizes) -> TensorDictModule:
    """``LATENT, IS_INIT -> AUX_COMPASS``; ``sizes`` as :class:`CompassHead`'s."""
    return TensorDictModule(
        CompassHead(latent_size, **sizes), in_keys=[keys.LATENT, keys.IS_INIT], out_keys=[keys.AUX_COMPASS]
    )

"""Spatial-Temporal Precognition heads (SPEC §6): human count, positions, future trajectories.

Each head is an :class:`~falcon.modules.sequence_head.EpisodeSequenceHead`
(LSTM -> episode-masked self-attention -> MLP) over the trunk's latent δ_R,
wrapped as a ``TensorDictModule`` reading ``(B, T, ...)`` sequences (or
``(B, ...)`` single steps):

=========== ================================================ ======================================
head        reads                                            writes
=========== ================================================ ======================================
count       ``LATENT``, ``IS_INIT``                          ``AUX_COUNT_LOGITS`` ``(B, T, M + 1)``
position    ``+ HUMAN_COUNT`` (N, one-hot)                    ``AUX_HUMAN_POS`` ``(B, T, M, 2)``
trajectory  ``+ HUMAN_COUNT``, ``HUMAN_POS`` (oracle P)       ``AUX_HUMAN_FUTURE`` ``(B, T, M, H, 2)``
=========== ================================================ ======================================

Positions are in the robot frame, metres, as the targets (``falcon/keys.py``).
The trajectory head uses a 2-layer bidirectional LSTM (SPEC §6) and predicts
each future point as an offset from the human's current position P.
Outputs for absent humans are not zeroed: the losses mask them.

>>> import torch
>>> from falcon import keys
>>> from tensordict import TensorDict
>>> head = make_trajectory_head(latent_size=16, hidden_size=8, num_heads=2)
>>> td = TensorDict({keys.LATENT: torch.randn(2, 7, 16), keys.IS_INIT: torch.zeros(2, 7, 1, dtype=torch.bool),
...                  keys.HUMAN_COUNT: torch.full((2, 7, 1), 3), keys.HUMAN_POS: torch.randn(2, 7, 6, 2)}, [2, 7])
>>> head(td)[keys.AUX_HUMAN_FUTURE].shape
torch.Size([2, 7, 6, 5, 2])
"""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from falcon import keys
from falcon.auxiliary.config import AuxConfig
from falcon.modules.sequence_head import EpisodeSequenceHead
from falcon.sim.config import SimConfig

# the defaults are the configs' (one place each): M and H of the env, widths of the aux group
_M, _H, _HIDDEN, _HEADS = SimConfig.max_humans, SimConfig.future_horizon, AuxConfig.hidden_size, AuxConfig.num_heads

__all__ = ["CountHead", "PositionHead", "TrajectoryHead", "make_count_head", "make_position_head", "make_trajectory_head"]


def count_one_hot(count: torch.Tensor, max_humans: int) -> torch.Tensor:
    """``(.., 1)`` int human counts -> ``(..., M + 1)`` float one-hot (clamped into 0..M)."""
    count = count.squeeze(-1).long().clamp(0, max_humans)
    return nn.functional.one_hot(count, max_humans + 1).float()


class CountHead(nn.Module):
    """δ_R -> logits over 0..M humans."""

    def __init__(self, latent_size: int, max_humans: int = _M, hidden_size: int = _HIDDEN, num_heads: int = _HEADS):
        super().__init__()
        self.max_humans = max_humans
        self.body = EpisodeSequenceHead(latent_size, max_humans + 1, hidden_size, num_heads=num_heads)

    def forward(self, latent: torch.Tensor, is_init: torch.Tensor) -> torch.Tensor:
        return self.body(latent, is_init)


class PositionHead(nn.Module):
    """(δ_R, N) -> M×2 current human positions (robot frame, metres)."""

    def __init__(self, latent_size: int, max_humans: int = _M, hidden_size: int = _HIDDEN, num_heads: int = _HEADS):
        super().__init__()
        self.max_humans = max_humans
        self.body = EpisodeSequenceHead(latent_size + max_humans + 1, max_humans * 2, hidden_size, num_heads=num_heads)

    def forward(self, latent: torch.Tensor, is_init: torch.Tensor, count: torch.Tensor) -> torch.Tensor:
        x = torch.cat([latent, count_one_hot(count, self.max_humans)], dim=-1)
        return self.body(x, is_init).unflatten(-1, (self.max_humans, 2))


class TrajectoryHead(nn.Module):
    """(δ_R, N, P) -> M×H×2 future positions t+1..t+H (robot frame, metres)."""

    def __init__(
        self,
        latent_size: int,
        max_humans: int = _M,
        horizon: int = _H,
        hidden_size: int = _HIDDEN,
        num_heads: int = _HEADS,
        lstm_layers: int = 2,  # SPEC §6: a 2-layer bidirectional LSTM
    ):
        super().__init__()
        self.max_humans, self.horizon = max_humans, horizon
        self.body = EpisodeSequenceHead(
            latent_size + max_humans + 1 + max_humans * 2,
            max_humans * horizon * 2,
            hidden_size,
            lstm_layers=lstm_layers,
            bidirectional=True,
            num_heads=num_heads,
        )

    def forward(self, latent: torch.Tensor, is_init: torch.Tensor, count: torch.Tensor, positions: torch.Tensor) -> torch.Tensor:
        x = torch.cat([latent, count_one_hot(count, self.max_humans), positions.flatten(-2)], dim=-1)
        offsets = self.body(x, is_init).unflatten(-1, (self.max_humans, self.horizon, 2))
        return positions.unsqueeze(-2) + offsets


def make_count_head(latent_size: int, **sizes) -> TensorDictModule:
    """``LATENT, IS_INIT -> AUX_COUNT_LOGITS`` (see the module docstring); ``sizes`` as :class:`CountHead`'s."""
    return TensorDictModule(
        CountHead(latent_size, **sizes),
        in_keys=[keys.LATENT, keys.IS_INIT],
        out_keys=[keys.AUX_COUNT_LOGITS],
    )


def make_position_head(latent_size: int, **sizes) -> TensorDictModule:
    """``LATENT, IS_INIT, HUMAN_COUNT -> AUX_HUMAN_POS``; ``sizes`` as :class:`PositionHead`'s."""
    return TensorDictModule(
        PositionHead(latent_size, **sizes),
        in_keys=[keys.LATENT, keys.IS_INIT, keys.HUMAN_COUNT],
        out_keys=[keys.AUX_HUMAN_POS],
    )


def make_trajectory_head(latent_size: int, **sizes) -> TensorDictModule:
    """``LATENT, IS_INIT, HUMAN_COUNT, HUMAN_POS -> AUX_HUMAN_FUTURE``; ``sizes`` as :class:`TrajectoryHead`'s."""
    return TensorDictModule(
        TrajectoryHead(latent_size, **sizes),
        in_keys=[keys.LATENT, keys.IS_INIT, keys.HUMAN_COUNT, keys.HUMAN_POS],
        out_keys=[keys.AUX_HUMAN_FUTURE],
    )

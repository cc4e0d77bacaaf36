"""Self-attention over time inside padded episode segments (SPEC §6: Q = K = V).

The input is one episode per row, ``(N, L, D)``, padded after its end (see
:mod:`falcon.modules.segments`); a step attends only to real steps of its own
row, so attention never crosses an episode start. With ``causal=True`` a step
also attends only to itself and earlier steps of its episode.

>>> import torch
>>> attn = EpisodeSelfAttention(8, num_heads=2, causal=True)
>>> x = torch.randn(3, 5, 8)
>>> valid = torch.tensor([[1, 1, 1, 0, 0], [1, 1, 1, 1, 1], [1, 0, 0, 0, 0]], dtype=torch.bool)
>>> attn(x, valid).shape
torch.Size([3, 5, 8])
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["EpisodeSelfAttention"]


class EpisodeSelfAttention(nn.Module):
    """Multi-head self-attention with queries, keys and values all from the same sequence.

    Args:
        dim: feature width D (divisible by ``num_heads``).
        num_heads: attention heads.
        causal: attend only to the current and earlier steps.
        dropout: attention-weight dropout (training only).
    """

    def __init__(self, dim: int, num_heads: int = 4, causal: bool = True, dropout: float = 0.0):
        super().__init__()
        if dim % num_heads:
            raise ValueError(f"attention width {dim} is not divisible by num_heads={num_heads}")
        self.num_heads = num_heads
        self.causal = causal
        self.attn = nn.MultiheadAttention(dim, num_heads, dropout=dropout, batch_first=True)

    def mask(self, valid: torch.Tensor) -> torch.Tensor:
        """``(N, L, L)`` bool, True where query ``i`` may NOT attend to key ``j``."""
        blocked = ~valid[:, None, :].expand(-1, valid.shape[1], -1)
        if self.causal:
            length = valid.shape[1]
            future = torch.ones(length, length, dtype=torch.bool, device=valid.device).triu(1)
            blocked = blocked | future
        # every query keeps at least key 0 (its episode's first step): no all-masked row, no NaN
        return blocked

    def forward(self, x: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """Attends within each row of ``x`` ``(N, L, D)``; ``valid`` ``(N, L)`` marks real steps."""
        attn_mask = self.mask(valid).repeat_interleave(self.num_heads, dim=0)
        out, _ = self.attn(x, x, x, attn_mask=attn_mask, need_weights=False)
        return out

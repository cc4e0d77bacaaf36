"""Self-attention over time inside episodes (SPEC §6: Q = K = V).

The input is a batch of rows ``(N, L, D)`` with the episode of every step,
``(N, L)`` ids (a row of a minibatch holds several episodes, see
:mod:`falcon.modules.segments`); a step attends only to steps of its own
row and episode, so attention never crosses an episode start. With
``causal=True`` a step also attends only to itself and earlier steps.

Two paths compute it, with the same parameters (one
``nn.MultiheadAttention``, so checkpoints hold the same keys either way):
``torch.nn.functional.scaled_dot_product_attention`` with a boolean mask (the
fused speed path, ``aux.fused_attention``; on/off in BENCHMARKS.md "SPM heads
in a tiny PPO update"), or ``nn.MultiheadAttention`` itself (off).

>>> import torch
>>> attn = EpisodeSelfAttention(8, num_heads=2, causal=True)
>>> x = torch.randn(2, 5, 8)
>>> episode = torch.tensor([[0, 0, 0, 1, 1], [0, 0, 0, 0, 0]])
>>> fused = attn(x, episode)
>>> attn.fused = False
>>> torch.allclose(attn(x, episode), fused, atol=1e-6)
True
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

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
        #: scaled_dot_product_attention on this module's parameters (aux.fused_attention); off, nn.MultiheadAttention
        self.fused = True

    def allowed(self, episode: torch.Tensor) -> torch.Tensor:
        """``(N, L, L)`` bool, True where query ``i`` may attend to key ``j`` (same episode; ``j <= i`` if causal).

        Every query may attend at least to itself: no all-masked row, no NaN.
        """
        allowed = episode[:, :, None] == episode[:, None, :]
        if self.causal:
            allowed = allowed & torch.ones(allowed.shape[1:], dtype=torch.bool, device=episode.device).tril()
        return allowed

    def forward(self, x: torch.Tensor, episode: torch.Tensor) -> torch.Tensor:
        """Attends within each episode of each row of ``x`` ``(N, L, D)``; ``episode`` ``(N, L)`` ids."""
        allowed = self.allowed(episode)
        attn = self.attn
        if not self.fused:
            blocked = (~allowed).repeat_interleave(self.num_heads, dim=0)
            return attn(x, x, x, attn_mask=blocked, need_weights=False)[0]
        q, k, v = F.linear(x, attn.in_proj_weight, attn.in_proj_bias).chunk(3, dim=-1)
        heads = [t.unflatten(-1, (self.num_heads, -1)).transpose(1, 2) for t in (q, k, v)]  # (N, heads, L, D/heads)
        out = F.scaled_dot_product_attention(*heads, attn_mask=allowed[:, None],
                                             dropout_p=attn.dropout if self.training else 0.0)
        return attn.out_proj(out.transpose(1, 2).flatten(2))

"""The auxiliary-head body of SPEC §6: LSTM encoder -> self-attention -> MLP, per episode.

Every auxiliary head (count, position, trajectory, risk, compass) is one
:class:`EpisodeSequenceHead` with its own inputs and output width. Over a
``(B, T)`` batch it:

1. cuts each row into episode segments at ``is_init`` (:mod:`~falcon.modules.segments`);
2. runs its LSTM over each segment from a zero state (packed, so a
   bidirectional LSTM's backward pass starts at the episode's last step in the
   batch, not in the next episode);
3. applies :class:`~falcon.modules.attention.EpisodeSelfAttention` inside each
   segment, with a residual connection and LayerNorm;
4. maps every step through a 2-layer MLP.

So no information crosses an episode start in either direction.
Causality: a unidirectional head (count, position, risk, compass) uses causal
attention, so its output at step t depends on steps ≤ t of the episode only,
as a deployed estimator would; the trajectory head's bidirectional LSTM reads
the whole episode segment anyway, so its attention is not causal.

A ``(B, F)`` input is a batch of single steps, each treated as its own
``T = 1`` segment; inputs with more leading dims are folded into ``B``.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence, pad_packed_sequence

from falcon.modules.attention import EpisodeSelfAttention
from falcon.modules.segments import EpisodeSegments

__all__ = ["EpisodeSequenceHead"]


class EpisodeSequenceHead(nn.Module):
    """LSTM -> masked self-attention -> MLP over episode segments.

    Args:
        in_features: input width per step.
        out_features: output width per step.
        hidden_size: LSTM hidden size (per direction) and MLP width.
        lstm_layers: stacked LSTM layers.
        bidirectional: bidirectional LSTM (the trajectory head).
        num_heads: attention heads; must divide the LSTM output width.
        causal: causal attention; defaults to ``not bidirectional``.
    """

    def __init__(
        self,
        in_features: int,
        out_features: int,
        hidden_size: int = 128,
        lstm_layers: int = 1,
        bidirectional: bool = False,
        num_heads: int = 4,
        causal: bool | None = None,
    ):
        super().__init__()
        self.in_features, self.out_features = in_features, out_features
        self.lstm = nn.LSTM(in_features, hidden_size, num_layers=lstm_layers, batch_first=True, bidirectional=bidirectional)
        width = hidden_size * (2 if bidirectional else 1)
        self.attention = EpisodeSelfAttention(width, num_heads, causal=not bidirectional if causal is None else causal)
        self.norm = nn.LayerNorm(width)
        self.mlp = nn.Sequential(nn.Linear(width, hidden_size), nn.ReLU(inplace=True), nn.Linear(hidden_size, out_features))

    def forward(self, x: torch.Tensor, is_init: torch.Tensor) -> torch.Tensor:
        """``x`` ``(.., T, F)`` with ``is_init`` ``(.., T[, 1])`` -> ``(.., T, out)``; ``(B, F)`` -> ``(B, out)``."""
        single = x.dim() == 2
        if single:
            x = x.unsqueeze(1)
            is_init = torch.ones(x.shape[0], 1, dtype=torch.bool, device=x.device)
        lead = x.shape[:-1]
        x = x.reshape(-1, lead[-1], x.shape[-1])
        is_init = is_init.reshape(x.shape[0], x.shape[1])
        seg = EpisodeSegments.from_is_init(is_init)
        padded = seg.pad(x)
        packed = pack_padded_sequence(padded, seg.lengths, batch_first=True, enforce_sorted=False)
        h, _ = self.lstm(packed)
        h, _ = pad_packed_sequence(h, batch_first=True, total_length=seg.max_length)
        h = self.norm(h + self.attention(h, seg.valid()))
        y = seg.unpad(self.mlp(h)).reshape(*lead, self.out_features)
        return y.squeeze(-2) if single else y

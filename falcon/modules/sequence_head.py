"""The auxiliary-head body of SPEC §6: LSTM encoder -> self-attention -> MLP, per episode.

Every auxiliary head (count, position, trajectory, risk, compass) is one
:class:`EpisodeSequenceHead` with its own inputs and output width. Over a
``(B, T)`` batch it:

1. cuts each row into episode segments at ``is_init`` (:mod:`~falcon.modules.segments`)
   and groups them by length (``EpisodeSegments.by_length``: a fresh policy's
   episodes last a few steps, so padding all to the longest would run the
   LSTM over many more steps than there are). A speed path, switched by
   ``aux.group_by_length`` (:func:`set_length_grouping`; off: every segment
   padded to the batch's longest), on/off in BENCHMARKS.md "Speed paths";
2. runs its LSTM over each segment from a zero state, with segments padded
   at their end (within their group): a forward direction never reads the padding before a valid
   step, and a bidirectional LSTM's reverse direction runs forward over each
   segment flipped in place (so it starts at the episode's last step in the
   batch, not in the padding or the next episode). No packed sequences: on CPU
   those take PyTorch's step-by-step path instead of the fused one;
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
from torch.func import functional_call

from falcon.auxiliary.config import AuxConfig
from falcon.modules.attention import EpisodeSelfAttention
from falcon.modules.segments import EpisodeSegments

__all__ = ["EpisodeSequenceHead", "set_length_grouping"]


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
        hidden_size: int = AuxConfig.hidden_size,
        lstm_layers: int = 1,
        bidirectional: bool = False,
        num_heads: int = AuxConfig.num_heads,
        causal: bool | None = None,
    ):
        super().__init__()
        self.in_features, self.out_features = in_features, out_features
        self.lstm = nn.LSTM(in_features, hidden_size, num_layers=lstm_layers, batch_first=True, bidirectional=bidirectional)
        # one-layer forward LSTMs that run the bidirectional LSTM's layers with its parameters (functional_call);
        # on the meta device (they hold no weights of their own) and out of the module tree, so the state dict
        # and the optimizer see only self.lstm
        self._layer_runners = [nn.LSTM(in_features if i == 0 else 2 * hidden_size, hidden_size, batch_first=True,
                                       device="meta") for i in range(lstm_layers)] if bidirectional else []
        width = hidden_size * (2 if bidirectional else 1)
        self.attention = EpisodeSelfAttention(width, num_heads, causal=not bidirectional if causal is None else causal)
        self.norm = nn.LayerNorm(width)
        self.mlp = nn.Sequential(nn.Linear(width, hidden_size), nn.ReLU(inplace=True), nn.Linear(hidden_size, out_features))
        #: run segments in groups of similar length (aux.group_by_length); off, all padded to the longest
        self.group_by_length = True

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
        groups = seg.by_length() if self.group_by_length else []
        if len(groups) <= 1:
            y = self._segments(seg.pad(x), seg).reshape(-1, self.out_features)
        else:  # each length group padded to its own longest segment; steps back in order
            flat = x.flatten(0, 1)
            order = torch.cat([steps for steps, _ in groups])
            outputs = torch.cat([self._segments(group.pad(flat[steps]), group) for steps, group in groups])
            y = outputs.new_empty(outputs.shape).index_copy(0, order, outputs)
        y = y.reshape(*lead, self.out_features)
        return y.squeeze(-2) if single else y

    def _segments(self, padded: torch.Tensor, seg: EpisodeSegments) -> torch.Tensor:
        """LSTM, attention, norm and MLP over ``(N, L, F)`` end-padded segments -> their real steps' outputs."""
        h = self._bidirectional(padded, seg) if self.lstm.bidirectional else self.lstm(padded)[0]
        h = seg.unpad(h + self.attention(h, seg.valid()))
        return self.mlp(self.norm(h))

    def _bidirectional(self, padded: torch.Tensor, seg: EpisodeSegments) -> torch.Tensor:
        """The bidirectional stacked LSTM over end-padded segments, each direction from a zero state at its episode end."""
        steps = torch.arange(seg.max_length, device=padded.device)
        lengths = seg.lengths.to(padded.device)[:, None]
        flip = torch.where(steps[None, :] < lengths, lengths - 1 - steps[None, :], steps[None, :])  # (N, L), an involution
        h = padded
        for layer, runner in enumerate(self._layer_runners):
            outputs = []
            for suffix, reverse in (("", False), ("_reverse", True)):
                params = {f"{name}_l0": getattr(self.lstm, f"{name}_l{layer}{suffix}")
                          for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh")}
                inp = _gather_steps(h, flip) if reverse else h
                out = functional_call(runner, params, (inp,))[0]
                outputs.append(_gather_steps(out, flip) if reverse else out)
            h = torch.cat(outputs, dim=-1)
        return h


def set_length_grouping(module: nn.Module, on: bool) -> int:
    """Sets ``group_by_length`` of every :class:`EpisodeSequenceHead` inside ``module``; returns how many."""
    heads = [m for m in module.modules() if isinstance(m, EpisodeSequenceHead)]
    for m in heads:
        m.group_by_length = bool(on)
    return len(heads)


def _gather_steps(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``x[n, index[n, t]]`` for an ``(N, L, F)`` tensor and an ``(N, L)`` index."""
    return x.gather(1, index[..., None].expand(-1, -1, x.shape[-1]))

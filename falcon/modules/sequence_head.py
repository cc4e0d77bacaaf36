"""The auxiliary-head body of SPEC §6: LSTM encoder -> self-attention -> MLP, per episode.

Every auxiliary head (count, position, trajectory, risk, compass) is one
:class:`EpisodeSequenceHead` with its own inputs and output width. Over a
``(B, T)`` batch it:

1. runs its LSTM over each episode from a zero state, in one of two layouts
   (:mod:`~falcon.modules.segments`) that compute the same function:

   - packed rows (``aux.packed_episodes``, the speed path; on/off in
     BENCHMARKS.md, the ``aux.packed_episodes`` rows of the SPM heads'
     benchmark, benchmarks/heads_cost.py, in the training benchmark): each row's episodes back to back
     (not PyTorch's packed sequences), one reset step between two of them,
     one LSTM call per layer over
     the whole minibatch. Each layer reads one more input feature, 1.0 on
     reset steps, through a fixed weight column of ``_CLOSED`` on its input
     and forget gates (not a parameter: the state dict is ``nn.LSTM``'s).
     On a reset step both gates are exactly 0, so the cell and hidden state
     become exactly 0 and no gradient crosses it, in either direction; a
     bidirectional LSTM runs as ``nn.LSTM`` itself, its reverse direction
     reset at each episode end likewise;
   - padded segments (off): each row cut into episode segments at ``is_init``,
     padded at their end, grouped by length (``EpisodeSegments.groups``,
     ``aux.group_by_length``, :func:`set_length_grouping`; on/off in
     BENCHMARKS.md "Speed paths"; off: every segment padded to the batch's
     longest). A bidirectional LSTM's reverse direction runs forward over
     each segment flipped in place (so it starts at the episode's last step,
     not in the padding or the next episode). No packed sequences: on CPU
     those take PyTorch's step-by-step path instead of the fused one;
2. applies :class:`~falcon.modules.attention.EpisodeSelfAttention` over each
   row, every step attending to its own episode only, with a residual
   connection and LayerNorm;
3. maps every step through a 2-layer MLP.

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
from falcon.modules.segments import EpisodeRows, EpisodeSegments

__all__ = ["EpisodeSequenceHead", "set_head_speed_paths", "set_length_grouping"]

#: input- and forget-gate pre-activation on a reset step, far below where float32's sigmoid is exactly 0.0 (about -104)
_CLOSED = -1.0e4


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
        width = hidden_size * (2 if bidirectional else 1)
        # one-layer LSTMs that run self.lstm's layers with its parameters (functional_call); on the meta device
        # (they hold no weights of their own) and out of the module tree, so the state dict and the optimizer
        # see only self.lstm. Padded segments: forward-only runners of the bidirectional LSTM's directions;
        # packed rows: each layer as self.lstm has it, reading the reset feature as one more input
        self._layer_runners = [nn.LSTM(in_features if i == 0 else width, hidden_size, batch_first=True,
                                       device="meta") for i in range(lstm_layers)] if bidirectional else []
        self._packed_runners = [nn.LSTM((in_features if i == 0 else width) + 1, hidden_size, batch_first=True,
                                        bidirectional=bidirectional, device="meta") for i in range(lstm_layers)]
        self.attention = EpisodeSelfAttention(width, num_heads, causal=not bidirectional if causal is None else causal)
        self.norm = nn.LayerNorm(width)
        self.mlp = nn.Sequential(nn.Linear(width, hidden_size), nn.ReLU(inplace=True), nn.Linear(hidden_size, out_features))
        #: each row's episodes back to back in one LSTM call (aux.packed_episodes); off, padded segments
        self.packed_episodes = True
        #: padded segments run in groups of similar length (aux.group_by_length); off, all padded to the longest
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
        if self.packed_episodes:
            rows = EpisodeRows.from_is_init(is_init)
            h, episode = rows.unpack(self._packed_lstm(rows.pack(x))), rows.episode
        else:
            seg = EpisodeSegments.from_is_init(is_init)
            h, episode = self._segment_lstm(x, seg), seg.segment
        y = self.mlp(self.norm(h + self.attention(h, episode))).reshape(*lead, self.out_features)
        return y.squeeze(-2) if single else y

    def _packed_lstm(self, packed: torch.Tensor) -> torch.Tensor:
        """The LSTM over packed rows ``(B, L, F + 1)`` (reset feature last), one call per layer -> ``(B, L, width)``."""
        reset = packed[..., -1:]
        h = packed
        for layer, runner in enumerate(self._packed_runners):
            params = {}
            for suffix in ("", "_reverse") if self.lstm.bidirectional else ("",):
                weight_ih = getattr(self.lstm, f"weight_ih_l{layer}{suffix}")
                params[f"weight_ih_l0{suffix}"] = torch.cat([weight_ih, _reset_column(weight_ih)], dim=1)
                for name in ("weight_hh", "bias_ih", "bias_hh"):
                    params[f"{name}_l0{suffix}"] = getattr(self.lstm, f"{name}_l{layer}{suffix}")
            h = functional_call(runner, params, (h if layer == 0 else torch.cat([h, reset], dim=-1),))[0]
        return h

    def _segment_lstm(self, x: torch.Tensor, seg: EpisodeSegments) -> torch.Tensor:
        """The LSTM over ``x`` ``(B, T, F)`` as padded segments (in length groups) -> ``(B, T, width)``."""
        return seg.map_padded(x, lambda padded, lengths, ids: self._padded_lstm(padded, lengths), self.group_by_length)

    def _padded_lstm(self, padded: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """The LSTM over ``(N, L, F)`` end-padded segments of ``(N,)`` ``lengths``, each from a zero state."""
        return self._bidirectional(padded, lengths) if self.lstm.bidirectional else self.lstm(padded)[0]

    def _bidirectional(self, padded: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """The bidirectional stacked LSTM over end-padded segments, each direction from a zero state at its episode end."""
        steps = torch.arange(padded.shape[1], device=padded.device)
        lengths = lengths.to(padded.device)[:, None]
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


def set_head_speed_paths(module: nn.Module, *, packed_episodes: bool | None = None, group_by_length: bool | None = None,
                         fused_attention: bool | None = None) -> int:
    """Switches the speed paths of every :class:`EpisodeSequenceHead` inside ``module`` (``None``: unchanged).

    ``packed_episodes``, ``group_by_length`` and ``fused_attention`` are the
    ``aux.*`` config keys of the same names. Returns how many heads.
    """
    heads = [m for m in module.modules() if isinstance(m, EpisodeSequenceHead)]
    for m in heads:
        if packed_episodes is not None:
            m.packed_episodes = bool(packed_episodes)
        if group_by_length is not None:
            m.group_by_length = bool(group_by_length)
        if fused_attention is not None:
            m.attention.fused = bool(fused_attention)
    return len(heads)


def set_length_grouping(module: nn.Module, on: bool) -> int:
    """Sets ``group_by_length`` of every :class:`EpisodeSequenceHead` inside ``module``; returns how many."""
    return set_head_speed_paths(module, group_by_length=on)


def _reset_column(weight_ih: torch.Tensor) -> torch.Tensor:
    """The ``(4H, 1)`` input weight of the reset feature: ``_CLOSED`` on the input and forget gates (gates i, f, g, o)."""
    column = weight_ih.new_zeros(weight_ih.shape[0], 1)
    column[: weight_ih.shape[0] // 2] = _CLOSED
    return column


def _gather_steps(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``x[n, index[n, t]]`` for an ``(N, L, F)`` tensor and an ``(N, L)`` index."""
    return x.gather(1, index[..., None].expand(-1, -1, x.shape[-1]))

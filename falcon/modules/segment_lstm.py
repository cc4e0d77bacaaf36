"""The trunk's stacked LSTM over a ``(B, T)`` training batch, one fused call per group of episode segments.

torchrl's ``LSTMModule`` in recurrent mode cuts every row at its ``is_init``
steps, pads the pieces and runs them through ``nn.LSTM`` as a
``PackedSequence`` (torchrl 0.15), so that each piece starts from the
recurrent state stored at its first step. On CPU a packed sequence takes
PyTorch's step-by-step LSTM path, one set of small matmuls per time step and
layer in the forward and again in the backward; a trained policy's rows of
one or two long episodes pay for all ``T`` of them.

:func:`lstm_over_segments` computes the same latent with the fused kernel:
the segments (:class:`~falcon.modules.segments.EpisodeSegments`) are padded at
their end, grouped by length (``2^(k-1) < length <= 2^k``, so padding at most
doubles a group's steps), and each group is one ``nn.LSTM`` call from the
states stored at its segments' first steps. The LSTM is causal, so the end
padding changes nothing at a segment's real steps. It is the trunk's
``model.segment_lstm`` speed path (on/off in BENCHMARKS.md "Speed paths");
it writes the latent only, not torchrl's per-segment final states (nothing
reads those from a training batch: the next rollout starts from the states
the collection stored).
"""

from __future__ import annotations

import torch
from torch import nn

from falcon.modules.segments import EpisodeSegments

__all__ = ["lstm_over_segments"]


def lstm_over_segments(lstm: nn.LSTM, x: torch.Tensor, is_init: torch.Tensor, h: torch.Tensor,
                       c: torch.Tensor) -> torch.Tensor:
    """The top layer's output ``(B, T, hidden)`` of a batch-first ``lstm`` run over each episode segment.

    Args:
        lstm: a batch-first, unidirectional ``nn.LSTM`` without projections.
        x: ``(B, T, F)`` inputs.
        is_init: ``(B, T)`` or ``(B, T, 1)`` episode starts; every row's first step starts a segment.
        h, c: ``(B, T, layers, hidden)`` recurrent states stored at every step; a segment starts from
            those at its first step (torchrl's convention; the collection stores zeros at ``is_init``).
    """
    if not lstm.batch_first or lstm.bidirectional or lstm.proj_size:
        raise ValueError("lstm_over_segments runs a batch-first, unidirectional nn.LSTM without projections")
    seg = EpisodeSegments.from_is_init(is_init)
    first = (seg.position == 0).reshape(-1)  # each segment's first step, in segment order (row-major)
    h_first, c_first = h.flatten(0, 1)[first], c.flatten(0, 1)[first]  # (N, layers, hidden)
    return seg.map_padded(x, lambda padded, lengths, ids: _run(lstm, padded, h_first[ids], c_first[ids]))


def _run(lstm: nn.LSTM, padded: torch.Tensor, h: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
    """``lstm`` over ``(N, L, F)`` end-padded segments from ``(N, layers, hidden)`` states -> ``(N, L, hidden)``."""
    return lstm(padded, (h.transpose(0, 1).contiguous(), c.transpose(0, 1).contiguous()))[0]

"""Cut ``(B, T)`` sequences into episode segments (or lay a row's episodes back to back) and back, without Python loops.

A row of a training minibatch is one environment's rollout; ``is_init`` marks
the first step of every episode inside it (the row's first step starts a
segment whatever its flag, since the previous steps are not in the batch).
The auxiliary heads run their LSTMs and attention per segment, so nothing
flows between two episodes of the same row, in either time direction.
(torchrl's LSTMModule does the same with private helpers of
``torchrl.objectives.value.utils``; this public, index-based version pads to
the longest segment rather than to T.)

>>> import torch
>>> is_init = torch.tensor([[True, False, True, False, False], [False, False, False, False, True]])
>>> seg = EpisodeSegments.from_is_init(is_init)
>>> seg.lengths.tolist(), seg.num_segments, seg.max_length
([2, 3, 4, 1], 4, 4)
>>> x = torch.arange(10.0).reshape(2, 5, 1)
>>> seg.pad(x)[..., 0].tolist()
[[0.0, 1.0, 0.0, 0.0], [2.0, 3.0, 4.0, 0.0], [5.0, 6.0, 7.0, 8.0], [9.0, 0.0, 0.0, 0.0]]
>>> torch.equal(seg.unpad(seg.pad(x)), x)
True
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

__all__ = ["EpisodeRows", "EpisodeSegments"]


def episode_starts(is_init: torch.Tensor) -> torch.Tensor:
    """``(B, T)`` bool episode starts of a ``(B, T)`` or ``(B, T, 1)`` mask; every row's first step starts one."""
    if is_init.dim() == 3:
        is_init = is_init.squeeze(-1)
    if is_init.dim() != 2:
        raise ValueError(f"is_init must be (B, T) or (B, T, 1), got shape {tuple(is_init.shape)}")
    starts = is_init.bool().clone()
    starts[:, 0] = True
    return starts


@dataclass
class EpisodeSegments:
    """Where each step of a ``(B, T)`` batch sits in the padded ``(N, L)`` segment layout.

    Attributes:
        segment: ``(B, T)`` int64, global index of the step's segment (0..N-1, row-major).
        position: ``(B, T)`` int64, index of the step inside its segment.
        lengths: ``(N,)`` int64 steps per segment (on CPU, as ``pack_padded_sequence`` wants).
        num_segments: N.
        max_length: L, the longest segment.
    """

    segment: torch.Tensor
    position: torch.Tensor
    lengths: torch.Tensor
    num_segments: int
    max_length: int

    @classmethod
    def from_is_init(cls, is_init: torch.Tensor) -> EpisodeSegments:
        """Segments of a ``(B, T)`` (or ``(B, T, 1)``) boolean episode-start mask."""
        starts = episode_starts(is_init)
        steps = torch.arange(starts.shape[1], device=starts.device).expand_as(starts)
        local = starts.long().cumsum(dim=1) - 1
        per_row = starts.long().sum(dim=1)
        offset = per_row.cumsum(dim=0) - per_row
        segment = local + offset[:, None]
        start_step = torch.cummax(torch.where(starts, steps, torch.zeros_like(steps)), dim=1).values
        position = steps - start_step
        num_segments = int(per_row.sum())
        lengths = torch.bincount(segment.reshape(-1), minlength=num_segments).cpu()
        return cls(segment, position, lengths, num_segments, int(lengths.max()))

    def by_length(self) -> list[tuple[torch.Tensor, EpisodeSegments]]:
        """The segments in groups of similar length: ``[(steps, group), ...]``, shortest group first.

        Group ``k`` holds the segments of ``2^(k-1) < length <= 2^k`` steps, so
        padding a group to its own longest segment at most doubles its steps
        (padding every segment to the longest one of the batch can cost far
        more: a fresh policy's episodes last a few steps, beside a few long ones).
        ``steps`` are the group's flat step indices into ``B·T`` (row-major);
        ``group`` is an :class:`EpisodeSegments` over those steps alone
        (``segment``/``position`` 1-D, segments renumbered from 0), so
        ``group.pad(x.flatten(0, 1)[steps])`` is its ``(N_k, L_k, *F)`` layout.
        """
        bucket = torch.ceil(torch.log2(self.lengths.double())).long()  # (N,) on CPU; length 1 -> 0
        segment = self.segment.reshape(-1)
        position = self.position.reshape(-1)
        step_bucket = bucket.to(segment.device)[segment]
        groups = []
        for k in torch.unique(bucket).tolist():
            members = (bucket == k).nonzero().squeeze(1)  # segment ids in this group, ascending
            renumber = torch.full((self.num_segments,), -1, dtype=torch.long)
            renumber[members] = torch.arange(len(members))
            steps = (step_bucket == k).nonzero().squeeze(1)
            lengths = self.lengths[members]
            group = EpisodeSegments(renumber.to(segment.device)[segment[steps]], position[steps], lengths,
                                    len(members), int(lengths.max()))
            groups.append((steps, group))
        return groups

    def map_padded(self, x: torch.Tensor, fn, by_length: bool = True) -> torch.Tensor:
        """``fn`` over the end-padded segments of ``(B, T, *F)`` ``x``; its outputs back in ``(B, T, *G)`` layout.

        ``fn(padded, segments, ids)`` gets an ``(N_k, L_k, *F)`` layout, its
        :class:`EpisodeSegments` and the ``(N_k,)`` ids of those segments in this
        batch's numbering, and returns ``(N_k, L_k, *G)``, each segment's outputs at
        its own steps. With ``by_length`` it runs once per length group
        (:meth:`by_length`), else once over every segment padded to the longest.
        """
        groups = self.by_length() if by_length else []
        if len(groups) <= 1:
            return self.unpad(fn(self.pad(x), self, torch.arange(self.num_segments, device=x.device)))
        flat, segment = x.flatten(0, 1), self.segment.reshape(-1)
        first = (self.position == 0).reshape(-1)
        outputs, order = [], []
        for steps, group in groups:  # each group padded to its own longest segment; steps back in order after
            outputs.append(group.unpad(fn(group.pad(flat[steps]), group, segment[steps[first[steps]]])))
            order.append(steps)
        out = torch.cat(outputs)
        return out.new_empty(out.shape).index_copy(0, torch.cat(order), out).unflatten(0, x.shape[:2])

    def pad(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, T, *F)`` (or ``(S, *F)`` for 1-D ``segment``) -> ``(N, L, *F)``, zeros after each segment's end."""
        out = x.new_zeros(self.num_segments, self.max_length, *x.shape[self.segment.dim():])
        return out.index_put((self.segment, self.position), x)

    def unpad(self, y: torch.Tensor) -> torch.Tensor:
        """``(N, L, *F)`` -> ``(B, T, *F)``, the inverse of :meth:`pad`."""
        return y[self.segment, self.position]

    def valid(self) -> torch.Tensor:
        """``(N, L)`` bool, True on real steps, False on padding."""
        steps = torch.arange(self.max_length, device=self.segment.device)
        return steps[None, :] < self.lengths.to(self.segment.device)[:, None]


@dataclass
class EpisodeRows:
    """Each row's episodes back to back, one reset step before every episode but the row's first.

    The layout of the auxiliary heads' packed LSTM path (``aux.packed_episodes``):
    one ``(B, L)`` LSTM call per layer instead of one per segment group. The
    packed input carries one more feature, 1.0 on reset steps (and on the
    padding after a row's end) and 0.0 on real steps; the LSTM's weight on it
    closes the input and forget gates, so a reset step leaves the state at
    exactly zero, in either time direction, and the next episode starts from
    a zero state as if it ran alone (``falcon/modules/sequence_head.py``).

    Attributes:
        index: ``(B, T)`` int64, where each step sits in its packed row (its step plus the resets before it).
        episode: ``(B, T)`` int64, the episode of each step within its row (0, 1, ...).
        reset: ``(B, L)`` bool, True on reset steps and end padding.
        length: L, the longest packed row (``T`` + its resets).

    >>> import torch
    >>> rows = EpisodeRows.from_is_init(torch.tensor([[True, False, True], [False, False, False]]))
    >>> rows.index.tolist(), rows.episode.tolist(), rows.length
    ([[0, 1, 3], [0, 1, 2]], [[0, 0, 1], [0, 0, 0]], 4)
    >>> rows.pack(torch.ones(2, 3, 1))[..., -1].tolist()  # the reset feature
    [[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    """

    index: torch.Tensor
    episode: torch.Tensor
    reset: torch.Tensor
    length: int

    @classmethod
    def from_is_init(cls, is_init: torch.Tensor) -> EpisodeRows:
        """The packed rows of a ``(B, T)`` (or ``(B, T, 1)``) boolean episode-start mask."""
        starts = episode_starts(is_init)
        episode = starts.long().cumsum(dim=1) - 1
        index = torch.arange(starts.shape[1], device=starts.device) + episode
        length = int(index[:, -1].max()) + 1
        reset = torch.ones(starts.shape[0], length, dtype=torch.bool, device=starts.device)
        reset[cls._rows(index), index] = False
        return cls(index, episode, reset, length)

    @staticmethod
    def _rows(index: torch.Tensor) -> torch.Tensor:
        return torch.arange(index.shape[0], device=index.device)[:, None].expand_as(index)

    def pack(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, T, F)`` -> ``(B, L, F + 1)``: steps at their packed places, zeros elsewhere, the reset feature last."""
        out = x.new_zeros(self.reset.shape[0], self.length, x.shape[-1])
        out = out.index_put((self._rows(self.index), self.index), x)
        return torch.cat([out, self.reset.unsqueeze(-1).to(x.dtype)], dim=-1)

    def unpack(self, y: torch.Tensor) -> torch.Tensor:
        """``(B, L, *F)`` -> ``(B, T, *F)``, the real steps back in place."""
        return y[self._rows(self.index), self.index]

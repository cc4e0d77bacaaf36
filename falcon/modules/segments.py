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
>>> groups = seg.groups(by_length=False)  # one group: every segment padded to the longest
>>> groups.pad(x)[0][..., 0].tolist()
[[0.0, 1.0, 0.0, 0.0], [2.0, 3.0, 4.0, 0.0], [5.0, 6.0, 7.0, 8.0], [9.0, 0.0, 0.0, 0.0]]
>>> [tuple(p.shape) for p in seg.groups().pad(x)]  # by length: 1 step, 2, 3-4
[(1, 1, 1), (1, 2, 1), (2, 4, 1)]
>>> torch.equal(groups.unpad(groups.pad(x)), x)
True
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

__all__ = ["EpisodeRows", "EpisodeSegments", "PaddedGroups"]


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

    def groups(self, by_length: bool = True) -> PaddedGroups:
        """The segments end-padded in groups of similar length (:class:`PaddedGroups`); ``by_length=False``: one group.

        Group ``k`` holds the segments of ``2^(k-1) < length <= 2^k`` steps, so
        padding a group to its own longest segment at most doubles its steps
        (padding every segment to the longest one of the batch can cost far
        more: a fresh policy's episodes last a few steps, beside a few long ones).
        """
        bucket = torch.ceil(torch.log2(self.lengths.double())).long() if by_length else \
            torch.zeros_like(self.lengths)  # (N,) on CPU; length 1 -> 0
        device = self.segment.device
        start = (self.position.reshape(-1) == 0).nonzero().squeeze(1)  # (N,) first flat step, in segment order
        sentinel = self.segment.numel()  # the zero row appended to the flat steps
        base = torch.empty(self.num_segments, dtype=torch.long)  # each segment's first slot in the padded buffer
        gathers, shapes, lengths, ids, offset = [], [], [], [], 0
        for k in torch.unique(bucket).tolist():
            members = (bucket == k).nonzero().squeeze(1)  # segment ids, ascending
            group_lengths = self.lengths[members]
            n, length = len(members), int(group_lengths.max())
            base[members] = offset + torch.arange(n) * length
            members = members.to(device)
            steps = torch.arange(length, device=device)
            gathers.append(torch.where(steps[None, :] < group_lengths.to(device)[:, None],
                                       start[members][:, None] + steps[None, :], sentinel).reshape(-1))
            shapes.append((n, length))
            lengths.append(group_lengths)
            ids.append(members)
            offset += n * length
        scatter = base.to(device)[self.segment.reshape(-1)] + self.position.reshape(-1)
        return PaddedGroups(torch.cat(gathers), scatter, tuple(self.segment.shape), shapes, lengths, ids)

    def map_padded(self, x: torch.Tensor, fn, by_length: bool = True) -> torch.Tensor:
        """``fn`` over the end-padded segments of ``(B, T, *F)`` ``x``; its outputs back in ``(B, T, *G)`` layout.

        ``fn(padded, lengths, ids)`` gets an ``(N_k, L_k, *F)`` layout, its
        segments' ``(N_k,)`` lengths (on CPU) and their ``(N_k,)`` ids in this
        batch's numbering, and returns ``(N_k, L_k, *G)``, each segment's outputs at
        its own steps. With ``by_length`` it runs once per length group
        (:meth:`groups`), else once over every segment padded to the longest.
        """
        groups = self.groups(by_length)
        return groups.unpad([fn(padded, lengths, ids) for padded, lengths, ids
                             in zip(groups.pad(x), groups.lengths, groups.ids, strict=True)])


@dataclass
class PaddedGroups:
    """Groups of end-padded episode segments, one after another in one flat buffer (:meth:`EpisodeSegments.groups`).

    One gather lays every group out and one gather puts the outputs back, so
    the cost does not grow with a copy per group and direction.

    Attributes:
        gather: ``(P,)`` int64, the flat step (row-major over ``B·T``) of each padded slot; ``B·T`` on padding.
        scatter: ``(B·T,)`` int64, the padded slot of each step.
        shape: ``(B, T)``.
        shapes: ``(N_k, L_k)`` per group, shortest segments first.
        lengths: ``(N_k,)`` int64 steps per segment of each group (on CPU).
        ids: ``(N_k,)`` int64 ids of each group's segments in the batch's numbering.
    """

    gather: torch.Tensor
    scatter: torch.Tensor
    shape: tuple[int, int]
    shapes: list[tuple[int, int]]
    lengths: list[torch.Tensor]
    ids: list[torch.Tensor]

    def pad(self, x: torch.Tensor) -> list[torch.Tensor]:
        """``(B, T, *F)`` -> one ``(N_k, L_k, *F)`` tensor per group, zeros after each segment's end."""
        flat = x.reshape(-1, *x.shape[2:])
        flat = torch.cat([flat, flat.new_zeros(1, *flat.shape[1:])])[self.gather]
        sizes = [n * length for n, length in self.shapes]
        return [part.view(n, length, *part.shape[1:])
                for part, (n, length) in zip(flat.split(sizes), self.shapes, strict=True)]

    def unpad(self, outputs: list[torch.Tensor]) -> torch.Tensor:
        """One ``(N_k, L_k, *G)`` output per group -> ``(B, T, *G)``, the inverse of :meth:`pad`."""
        flat = torch.cat([y.reshape(-1, *y.shape[2:]) for y in outputs])
        return flat[self.scatter].unflatten(0, self.shape)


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

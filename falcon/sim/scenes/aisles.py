"""Rows of stands with narrow aisles between them, for ``hall`` scenes (market, library, exhibition halls).

A hall room gets parallel rows along its longer side: each row ``depth`` deep,
``aisle`` apart, broken into stands by cross aisles, inside a walkway
``margin`` wide along the walls. Rows leave out whatever they would cover
(door zones, columns), so every aisle stays open at both ends. A robot and a
human (0.5 + 0.6 m wide) cannot pass each other in an aisle under 1.1 m and
barely in the others: this is what makes the zero-shot halls about as hard for
a human-blind planner as the apartments (see :mod:`falcon.sim.episodes.datasets`).

>>> import numpy as np
>>> rows = aisle_rows(np.random.default_rng(0), (0.0, 0.0, 12.0, 8.0), keep_clear=[])
>>> all(0.0 < r[0] < r[2] < 12.0 and 0.0 < r[1] < r[3] < 8.0 for r, _ in rows)
True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Rect = tuple[float, float, float, float]  # x0, y0, x1, y1


@dataclass(frozen=True)
class AisleRanges:
    """Ranges (metres) the rows of one room are drawn from, uniformly."""

    aisle: tuple[float, float] = (1.0, 1.35)  # free width between two rows
    depth: tuple[float, float] = (0.5, 0.9)  # depth of a row of stands
    stand: tuple[float, float] = (3.0, 8.0)  # length of one stand along its row
    cross: tuple[float, float] = (1.0, 1.4)  # cross aisle between two stands of a row
    margin: tuple[float, float] = (1.0, 1.3)  # walkway between the outermost rows and the walls
    height: tuple[float, float] = (0.9, 2.0)  # stand height: low counters the camera sees over, tall shelves
    min_stand: float = 1.0  # a piece of stand shorter than this is left out


DEFAULT_RANGES = AisleRanges()


def aisle_rows(rng: np.random.Generator, room: Rect, keep_clear: list[Rect], gap: float = 0.6,
               ranges: AisleRanges = DEFAULT_RANGES) -> list[tuple[Rect, float]]:
    """Stands ``[(rect, height), ...]`` filling ``room``, each ``gap`` away from every rect of ``keep_clear``."""
    x0, y0, x1, y1 = room
    along_x = (x1 - x0) >= (y1 - y0)
    u0, v0, u1, v1 = (x0, y0, x1, y1) if along_x else (y0, x0, y1, x1)
    aisle, depth = rng.uniform(*ranges.aisle), rng.uniform(*ranges.depth)
    margin = rng.uniform(*ranges.margin)
    inner = v1 - v0 - 2 * margin
    n_rows = int((inner + aisle) // (depth + aisle))
    if n_rows < 1:
        return []
    v = v0 + margin + (inner - (n_rows * depth + (n_rows - 1) * aisle)) / 2  # centre the rows across the room
    out = []
    for _ in range(n_rows):
        u = u0 + margin + rng.uniform(0.0, ranges.stand[0] / 2)  # stagger the cross aisles from row to row
        while u1 - margin - u >= ranges.min_stand:
            end = min(u + rng.uniform(*ranges.stand), u1 - margin)
            for a, b in _free_pieces(u, end, v, v + depth, keep_clear, gap, along_x):
                if b - a >= ranges.min_stand:
                    rect = (a, v, b, v + depth) if along_x else (v, a, v + depth, b)
                    out.append((tuple(float(c) for c in rect), float(rng.uniform(*ranges.height))))
            u = end + rng.uniform(*ranges.cross)
        v += depth + aisle
    return out


def _free_pieces(a: float, b: float, v0: float, v1: float, keep_clear: list[Rect], gap: float,
                 along_x: bool) -> list[tuple[float, float]]:
    """``[a, b]`` along the row minus the stretches within ``gap`` of a rect of ``keep_clear`` beside the row."""
    pieces = [(a, b)]
    for r in keep_clear:
        ru0, rv0, ru1, rv1 = (r[0], r[1], r[2], r[3]) if along_x else (r[1], r[0], r[3], r[2])
        if rv1 + gap <= v0 or rv0 - gap >= v1:
            continue  # not beside this row
        lo, hi = ru0 - gap, ru1 + gap
        pieces = [p for s, e in pieces for p in ((s, min(e, lo)), (max(s, hi), e)) if p[1] > p[0]]
    return pieces

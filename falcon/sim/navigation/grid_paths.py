"""Compiled kernels of :meth:`NavGrid.shortest_path`: an 8-connected A* cell path and its string pulling.

A reset plans two legs per human (start -> goal 1 -> goal 2); in Python
(skimage's MCP over the whole grid plus ~1,000 segment checks per reset) that
cost 20-30 ms a leg. Here both parts run in numba, ~1 ms a leg.

- :func:`astar_cells`: A* with the octile heuristic (consistent, so the first
  time the goal is popped its cost is optimal) over the cells of one island; a
  diagonal step is taken only when both orthogonal cells it passes are on the
  island, so the path never cuts a blocked corner (every pair of consecutive
  cells shares an edge or a free corner square).
- :func:`string_pull`: greedy line of sight, the same rule as
  :meth:`NavGrid.segment_is_navigable` (the segment is cut where it crosses
  grid lines and the cell under each piece's midpoint must be navigable).
"""

from __future__ import annotations

import heapq

import numba as nb
import numpy as np

_SQRT2 = np.sqrt(2.0)


@nb.njit(cache=True, nogil=True)
def astar_cells(islands, label, sy, sx, gy, gx, cost, parent):
    """``(K, 2)`` int64 ``[iy, ix]`` cells from ``(sy, sx)`` to ``(gy, gx)`` over cells where ``islands == label``.

    ``cost`` (float64, inf) and ``parent`` (int64) are flat scratch arrays of the
    grid's size, returned to those values on exit (so one pair serves every
    search on a grid). Empty ``(0, 2)`` when the goal cannot be reached.
    """
    ny, nx = islands.shape
    start, goal = sy * nx + sx, gy * nx + gx
    touched = [start]
    cost[start] = 0.0
    parent[start] = start
    heap = [(0.0, 0.0, start)]  # (f, -g: ties go to the deeper node, cell)
    dys = np.array([-1, 1, 0, 0, -1, -1, 1, 1])
    dxs = np.array([0, 0, -1, 1, -1, 1, -1, 1])
    found = False
    while heap:
        f, neg_g, cur = heapq.heappop(heap)
        if -neg_g > cost[cur]:  # a stale entry: the cell was reached more cheaply since
            continue
        if cur == goal:
            found = True
            break
        cy, cx = cur // nx, cur % nx
        for k in range(8):
            y, x = cy + dys[k], cx + dxs[k]
            if y < 0 or y >= ny or x < 0 or x >= nx or islands[y, x] != label:
                continue
            step = 1.0
            if k >= 4:  # diagonal: both orthogonal cells must be on the island
                if islands[cy, x] != label or islands[y, cx] != label:
                    continue
                step = _SQRT2
            nxt = y * nx + x
            g = cost[cur] + step
            if g < cost[nxt] - 1e-12:
                if parent[nxt] < 0:
                    touched.append(nxt)
                cost[nxt] = g
                parent[nxt] = cur
                ady, adx = abs(gy - y), abs(gx - x)
                h = max(ady, adx) + (_SQRT2 - 1.0) * min(ady, adx)
                heapq.heappush(heap, (g + h, -g, nxt))
    out = np.zeros((0, 2), np.int64)
    if found:
        length = 1
        c = goal
        while c != start:
            c = parent[c]
            length += 1
        out = np.empty((length, 2), np.int64)
        c = goal
        for i in range(length - 1, -1, -1):
            out[i, 0], out[i, 1] = c // nx, c % nx
            c = parent[c]
    for c in touched:
        cost[c] = np.inf
        parent[c] = -1
    return out


@nb.njit(cache=True, nogil=True)
def segment_clear(navigable, origin_x, origin_y, cell, ax, ay, bx, by):
    """True when every cell the segment ``a -> b`` (world metres) passes through is navigable."""
    ax, ay = (ax - origin_x) / cell, (ay - origin_y) / cell
    bx, by = (bx - origin_x) / cell, (by - origin_y) / cell
    dx, dy = bx - ax, by - ay
    n_x = 0
    if abs(dx) > 1e-12:
        n_x = max(0, int(np.floor(max(ax, bx))) - int(np.ceil(min(ax, bx))) + 1)
    n_y = 0
    if abs(dy) > 1e-12:
        n_y = max(0, int(np.floor(max(ay, by))) - int(np.ceil(min(ay, by))) + 1)
    ts = np.empty(2 + n_x + n_y)
    ts[0], ts[1] = 0.0, 1.0
    lo = np.ceil(min(ax, bx))
    for i in range(n_x):
        ts[2 + i] = (lo + i - ax) / dx
    lo = np.ceil(min(ay, by))
    for i in range(n_y):
        ts[2 + n_x + i] = (lo + i - ay) / dy
    ts = np.sort(np.minimum(np.maximum(ts, 0.0), 1.0))
    ny, nx = navigable.shape
    prev = ts[0]
    for i in range(1, len(ts)):
        t = ts[i]
        if t == prev:  # (np.unique in the Python rule: a repeated cut is one cut)
            continue
        m = 0.5 * (prev + t)
        ix, iy = int(np.floor(ax + m * dx)), int(np.floor(ay + m * dy))
        if ix < 0 or iy < 0 or ix >= nx or iy >= ny or not navigable[iy, ix]:
            return False
        prev = t
    return True


@nb.njit(cache=True, nogil=True)
def string_pull(points, navigable, origin_x, origin_y, cell):
    """Greedy line-of-sight smoothing of a navigable polyline ``(K, 2)`` (keeps its ends)."""
    n = len(points)
    keep = np.zeros(n, np.bool_)
    keep[0] = True
    anchor, j = 0, 1
    while j < n:
        # edge-neighbouring cells of the traced path always connect; further ones need sight
        if j == anchor + 1 or segment_clear(navigable, origin_x, origin_y, cell,
                                            points[anchor, 0], points[anchor, 1], points[j, 0], points[j, 1]):
            j += 1
            continue
        anchor = j - 1
        keep[anchor] = True
    keep[n - 1] = True
    return points[keep]

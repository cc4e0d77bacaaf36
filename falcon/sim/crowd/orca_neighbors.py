"""ORCA's agent neighbours: the ``max_neighbors`` nearest active agents within ``neighbor_dist``.

RVO2 keeps, for each agent, the nearest other agents by insertion and, once
``max_neighbors`` are held, shrinks the search range to the farthest one kept.
Two searches give the same list here:

- :func:`scan_neighbors` visits every agent of the batch element in index order
  (O(N²) per step): nothing to build, so it is the cheaper one for a few agents.
- :func:`grid_neighbors` visits only the 3 × 3 cells around the agent in a uniform
  grid of cells at least ``neighbor_dist`` wide, built once per batch element per
  step by :func:`build_grid` (a counting sort of the active agents, O(N)). A grid
  rather than RVO2's k-d tree: the agents' range is one fixed radius, the grid is
  built in one pass with no recursion, and in the open areas it is for, each
  agent sees a few cells' agents. In a dense cluster (every agent within a cell
  or two of every other) it visits as many agents as the scan.

Same list, same order: the scan inserts with a strict ``<`` and visits ``j`` in
index order, so it keeps the first ``max_neighbors`` agents in the order of
``(squared distance, index)`` among those strictly inside ``neighbor_dist``.
The grid visits agents in cell order and inserts by that pair, so it keeps the
same agents in the same order; the distances are the same expression of the
same numbers, hence the same bits (tests/test_orca_neighbors.py checks both
against a sort, and the velocities bitwise).

Which search runs: ``OrcaParams.neighbor_search`` ("auto", "grid", "scan"):
batch elements of at least :func:`grid_min_agents` agent slots use the grid
(:func:`falcon.sim.crowd.orca.uses_grid`), chosen per kernel at compile time, so
the scan's kernels carry no grid code. "auto" takes the grid from
:data:`AUTO_GRID_MIN_AGENTS` slots: the crossover row of BENCHMARKS.md, "ORCA
neighbour search: grid against scan" (whose open-area rows give the speed-up).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

NEIGHBOR_SEARCHES = ("auto", "grid", "scan")
#: Agent slots from which "auto" takes the grid (BENCHMARKS.md, "ORCA neighbour search", the crossover rows).
AUTO_GRID_MIN_AGENTS = 128
_NEVER = np.iinfo(np.int64).max  # grid_min_agents of "scan": no batch element has that many slots
# Cells are this much wider than neighbor_dist, so rounding in a coordinate's cell can never
# put two agents within range (by the computed distance) two cells apart.
_CELL_MARGIN = 1e-6
_CELLS_PER_AGENT = 4  # cap on the grid's cells (plus _MIN_CELLS); wider cells where agents spread further
_MIN_CELLS = 64


def grid_min_agents(search: str) -> int:
    """The agent-slot count from which the kernels use the grid, for an ``OrcaParams.neighbor_search``."""
    return {"grid": 0, "scan": _NEVER, "auto": AUTO_GRID_MIN_AGENTS}[search]


# The scan is inlined into the agent loop (called, it ran ~18 % slower at 1,000 agents); the grid's
# functions are called (inlined, they slowed the 6-human batched ORCA step by ~5 %; measured under load).
# The grid lives in the neighbour list's own two scratch arrays, after its n_agents + 1 slots, so the
# scan allocates no more than before.
# Ints: the list | each agent's cell (-1: not placed) | agents in cell order | nx, ny | each cell's first slot.
# Floats: the list | positions in cell order (x, y).
@nb.njit(cache=True, inline="always")
def _cell_at(n_agents):
    return n_agents + 1


@nb.njit(cache=True, inline="always")
def _order_at(n_agents):
    return 2 * n_agents + 1


@nb.njit(cache=True, inline="always")
def _dims_at(n_agents):
    return 3 * n_agents + 1


@nb.njit(cache=True, inline="always")
def _start_at(n_agents):
    return 3 * n_agents + 3


@nb.njit(cache=True, inline="always")
def neighbor_scratch(n_agents, with_grid):
    """``(nb_d, nb_j)``: the neighbour list's distances and indices, with room for the grid where ``with_grid``."""
    if with_grid:
        n_ints = _start_at(n_agents) + _CELLS_PER_AGENT * n_agents + _MIN_CELLS + 1
        n_floats = 3 * n_agents + 1
    else:
        n_ints = n_agents + 1
        n_floats = n_agents + 1
    return np.empty(n_floats), np.empty(n_ints, np.int64)


@nb.njit(cache=True, inline="always")
def scan_neighbors(b, i, pos, active, n_agents, neighbor_dist, max_neighbors, nb_d, nb_j):
    """RVO2's neighbour rule by visiting every agent: writes ``nb_d`` / ``nb_j``, returns the count."""
    px = pos[b, i, 0]
    py = pos[b, i, 1]
    range_sq = neighbor_dist * neighbor_dist
    n_nb = 0
    for j in range(n_agents):
        if j == i or not active[b, j]:
            continue
        d = (px - pos[b, j, 0]) ** 2 + (py - pos[b, j, 1]) ** 2
        if d < range_sq:
            if n_nb < max_neighbors:
                n_nb += 1
            k = n_nb - 1
            while k > 0 and d < nb_d[k - 1]:
                nb_d[k] = nb_d[k - 1]
                nb_j[k] = nb_j[k - 1]
                k -= 1
            nb_d[k] = d
            nb_j[k] = j
            if n_nb == max_neighbors:
                range_sq = nb_d[n_nb - 1]
    return n_nb


@nb.njit(cache=True)
def build_grid(b, pos, active, n_agents, neighbor_dist, nb_d, nb_j):
    """Sort the active agents of batch element ``b`` into the grid part of :func:`neighbor_scratch`.

    Agents at a non-finite position are left out (no distance to them is below
    the range, so the scan never keeps them either). Returns False where the
    agents' extent overflows: the caller scans instead.
    """
    x0 = math.inf
    y0 = math.inf
    x1 = -math.inf
    y1 = -math.inf
    for j in range(n_agents):
        x = pos[b, j, 0]
        y = pos[b, j, 1]
        if active[b, j] and math.isfinite(x) and math.isfinite(y):
            x0 = min(x0, x)
            y0 = min(y0, y)
            x1 = max(x1, x)
            y1 = max(y1, y)
    if x0 > x1:
        # No agent to place: a one-cell grid.
        x0 = 0.0
        y0 = 0.0
        x1 = 0.0
        y1 = 0.0
    w = x1 - x0
    h = y1 - y0
    if not (math.isfinite(w) and math.isfinite(h)):
        return False
    at_cell = _cell_at(n_agents)
    at_order = _order_at(n_agents)
    at_start = _start_at(n_agents)
    cap = nb_j.shape[0] - at_start - 1
    width = neighbor_dist * (1.0 + _CELL_MARGIN)
    # Wider cells (still >= neighbor_dist, so 3 x 3 still covers the range) where agents spread far apart.
    while (math.floor(w / width) + 1.0) * (math.floor(h / width) + 1.0) > cap:
        width *= 2.0
    nx = int(math.floor(w / width)) + 1
    ny = int(math.floor(h / width)) + 1
    inv = 1.0 / width
    nb_j[at_start:at_start + nx * ny + 1] = 0
    for j in range(n_agents):
        x = pos[b, j, 0]
        y = pos[b, j, 1]
        if active[b, j] and math.isfinite(x) and math.isfinite(y):
            c = min(int((y - y0) * inv), ny - 1) * nx + min(int((x - x0) * inv), nx - 1)
            nb_j[at_cell + j] = c
            nb_j[at_start + c + 1] += 1
        else:
            nb_j[at_cell + j] = -1
    for c in range(nx * ny):
        nb_j[at_start + c + 1] += nb_j[at_start + c]
    # Counting sort, in index order within a cell; a cell's start runs ahead as it fills, then is restored.
    for j in range(n_agents):
        c = nb_j[at_cell + j]
        if c >= 0:
            k = nb_j[at_start + c]
            nb_j[at_order + k] = j
            nb_d[n_agents + 1 + 2 * k] = pos[b, j, 0]
            nb_d[n_agents + 2 + 2 * k] = pos[b, j, 1]
            nb_j[at_start + c] = k + 1
    for c in range(nx * ny - 1, 0, -1):
        nb_j[at_start + c] = nb_j[at_start + c - 1]
    nb_j[at_start] = 0
    nb_j[_dims_at(n_agents)] = nx
    nb_j[_dims_at(n_agents) + 1] = ny
    return True


@nb.njit(cache=True)
def grid_neighbors(b, i, pos, n_agents, neighbor_dist, max_neighbors, nb_d, nb_j):
    """:func:`scan_neighbors`' list, from the 3 x 3 cells around agent ``i`` of :func:`build_grid`."""
    c = nb_j[_cell_at(n_agents) + i]
    if c < 0:
        return 0
    at_order = _order_at(n_agents)
    at_start = _start_at(n_agents)
    nx = nb_j[_dims_at(n_agents)]
    ny = nb_j[_dims_at(n_agents) + 1]
    cx = c % nx
    cy = c // nx
    px = pos[b, i, 0]
    py = pos[b, i, 1]
    range_sq = neighbor_dist * neighbor_dist
    n_nb = 0
    gx0 = max(cx - 1, 0)
    gx1 = min(cx + 1, nx - 1)
    for gy in range(max(cy - 1, 0), min(cy + 2, ny)):
        # A row's three cells are consecutive, so their agents are one run of slots.
        for k in range(nb_j[at_start + gy * nx + gx0], nb_j[at_start + gy * nx + gx1 + 1]):
            j = nb_j[at_order + k]
            if j == i:
                continue
            d = (px - nb_d[n_agents + 1 + 2 * k]) ** 2 + (py - nb_d[n_agents + 2 + 2 * k]) ** 2
            # The scan's strict "<" in index order keeps the least (d, j) pairs: compare the pair.
            if d < range_sq or (n_nb == max_neighbors and d == range_sq and j < nb_j[n_nb - 1]):
                if n_nb < max_neighbors:
                    n_nb += 1
                q = n_nb - 1
                while q > 0 and (d < nb_d[q - 1] or (d == nb_d[q - 1] and j < nb_j[q - 1])):
                    nb_d[q] = nb_d[q - 1]
                    nb_j[q] = nb_j[q - 1]
                    q -= 1
                nb_d[q] = d
                nb_j[q] = j
                if n_nb == max_neighbors:
                    range_sq = nb_d[n_nb - 1]
    return n_nb


@nb.njit(cache=True)
def neighbor_lists(pos, active, neighbor_dist, max_neighbors, grid_min):
    """``(count (B, N), index (B, N, K), squared distance (B, N, K))`` as the kernels choose them.

    The kernels' own path (the grid from ``grid_min`` agent slots, else the
    scan), for tests and inspection; rows of inactive agents have count 0.
    """
    n_batch, n_agents = active.shape
    k_max = max(max_neighbors, 1)
    count = np.zeros((n_batch, n_agents), np.int64)
    index = np.full((n_batch, n_agents, k_max), -1, np.int64)
    dist = np.full((n_batch, n_agents, k_max), np.nan)
    use_grid = max_neighbors > 0 and n_agents >= grid_min
    nb_d, nb_j = neighbor_scratch(n_agents, use_grid)
    for b in range(n_batch):
        on_grid = use_grid and build_grid(b, pos, active, n_agents, neighbor_dist, nb_d, nb_j)
        for i in range(n_agents):
            if not active[b, i] or max_neighbors == 0:
                continue
            if on_grid:
                n = grid_neighbors(b, i, pos, n_agents, neighbor_dist, max_neighbors, nb_d, nb_j)
            else:
                n = scan_neighbors(b, i, pos, active, n_agents, neighbor_dist, max_neighbors, nb_d, nb_j)
            count[b, i] = n
            index[b, i, :n] = nb_j[:n]
            dist[b, i, :n] = nb_d[:n]
    return count, index, dist

"""The compiled planner of NavGrid.shortest_path: optimal A* without corner cutting, exact segment checks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from falcon.sim.navigation import grid_paths


def _random_islands(rng, shape=(30, 40), blocked=0.3):
    grid = (rng.random(shape) > blocked).astype(np.int32)
    return grid


def _reference_cost(islands, label, start, goal):
    """Dijkstra over the same moves (8 neighbours, a diagonal only with both orthogonal cells free)."""
    ny, nx = islands.shape
    rows, cols, w = [], [], []
    for y in range(ny):
        for x in range(nx):
            if islands[y, x] != label:
                continue
            for dy, dx in ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)):
                v, u = y + dy, x + dx
                if not (0 <= v < ny and 0 <= u < nx) or islands[v, u] != label:
                    continue
                if dy and dx and (islands[y, u] != label or islands[v, x] != label):
                    continue
                rows.append(y * nx + x)
                cols.append(v * nx + u)
                w.append(np.sqrt(2.0) if dy and dx else 1.0)
    graph = coo_matrix((w, (rows, cols)), shape=(ny * nx, ny * nx)).tocsr()
    return dijkstra(graph, indices=start[0] * nx + start[1])[goal[0] * nx + goal[1]]


def test_astar_finds_an_optimal_path_that_never_cuts_a_corner():
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(12):
        islands = _random_islands(rng)
        cost = np.full(islands.size, np.inf)
        parent = np.full(islands.size, -1, np.int64)
        free = np.argwhere(islands == 1)
        for _ in range(6):
            s, g = free[rng.choice(len(free), 2, replace=False)]
            ref = _reference_cost(islands, 1, s, g)
            cells = grid_paths.astar_cells(islands, 1, int(s[0]), int(s[1]), int(g[0]), int(g[1]), cost, parent)
            assert np.isinf(cost).all() and (parent == -1).all()  # the scratch is handed back clean
            if not np.isfinite(ref):
                assert len(cells) == 0
                continue
            np.testing.assert_array_equal(cells[0], s)
            np.testing.assert_array_equal(cells[-1], g)
            step = np.diff(cells, axis=0)
            assert np.abs(step).max() == 1 and (np.abs(step).sum(1) > 0).all()
            assert all(islands[c[0], c[1]] == 1 for c in cells)
            diag = (step[:, 0] != 0) & (step[:, 1] != 0)
            for c, d in zip(cells[:-1][diag], step[diag]):  # both cells beside a diagonal step are free
                assert islands[c[0], c[1] + d[1]] == 1 and islands[c[0] + d[0], c[1]] == 1
            length = np.where(diag, np.sqrt(2.0), 1.0).sum()
            assert length == pytest.approx(ref, abs=1e-9)
            checked += 1
    assert checked > 30


def _reference_segment_clear(navigable, a, b):
    """The rule in words: cut the segment where it crosses grid lines, test the cell under each piece's midpoint."""
    d = b - a
    ts = [0.0, 1.0]
    for k in range(2):
        if abs(d[k]) > 1e-12:
            for line in range(int(np.ceil(min(a[k], b[k]))), int(np.floor(max(a[k], b[k]))) + 1):
                ts.append((line - a[k]) / d[k])
    ts = sorted(set(min(max(t, 0.0), 1.0) for t in ts))
    for t0, t1 in zip(ts[:-1], ts[1:]):
        x, y = a + 0.5 * (t0 + t1) * d
        ix, iy = int(np.floor(x)), int(np.floor(y))
        if not (0 <= ix < navigable.shape[1] and 0 <= iy < navigable.shape[0]) or not navigable[iy, ix]:
            return False
    return True


def test_segment_clear_follows_the_exact_crossing_rule():
    rng = np.random.default_rng(1)
    navigable = rng.random((20, 25)) > 0.15
    cases = 0
    clear = 0
    for _ in range(3000):
        a = rng.random(2) * [25, 20]
        b = a + rng.normal(0, 3, 2) if rng.random() > 0.2 else np.round(a + rng.integers(-3, 4, 2))  # some on grid lines
        if rng.random() < 0.2:
            a = np.round(a)
        want = _reference_segment_clear(navigable, a, b)
        got = grid_paths.segment_clear(navigable, 0.0, 0.0, 1.0, *a, *b)  # (grid units: exact on grid lines)
        assert got == want, (a, b)
        cases += 1
        clear += want
    assert 0 < clear < cases  # both answers occur

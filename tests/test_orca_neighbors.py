"""ORCA's neighbour search: the grid keeps the scan's neighbours, in the scan's order, and so its velocities."""

from __future__ import annotations

import numpy as np
import pytest

from falcon.errors import FalconInputError
from falcon.sim.crowd.orca import OrcaParams, orca_batch_kernel, orca_step, uses_grid
from falcon.sim.crowd.orca_neighbors import AUTO_GRID_MIN_AGENTS, grid_min_agents, neighbor_lists

SCAN, GRID = grid_min_agents("scan"), grid_min_agents("grid")


def crowd(kind: str, n: int, seed: int, batch: int = 2):
    """``(pos, active)``: ``batch`` groups of ``n`` agents, a quarter inactive."""
    rng = np.random.default_rng(seed)
    if kind == "open":  # an open 100 x 100 m area
        pos = rng.uniform(0.0, 100.0, (batch, n, 2))
    elif kind == "clusters":  # dense knots of agents, ~1 m across
        centres = rng.uniform(0.0, 100.0, (batch, 5, 2))
        pos = np.take_along_axis(centres, rng.integers(0, 5, (batch, n, 1)), 1) + rng.normal(0.0, 1.0, (batch, n, 2))
    elif kind == "lattice":  # whole metres, indices shuffled: many exactly equal distances, across cells
        side = int(np.ceil(np.sqrt(n)))
        cells = np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2).astype(float)
        pos = np.stack([cells[rng.permutation(len(cells))[:n]] for _ in range(batch)])
    elif kind == "stacked":  # agents on top of each other (distance 0) and on a half-metre grid
        pos = rng.integers(0, 7, (batch, n, 2)) * 0.5
    elif kind == "spread":  # an open area plus agents kilometres away: the grid's cells widen
        pos = rng.uniform(0.0, 100.0, (batch, n, 2))
        pos[:, : n // 10] = rng.uniform(-1e6, 1e6, (batch, n // 10, 2))
    else:
        raise ValueError(kind)
    active = rng.random((batch, n)) > 0.25
    return pos, active


CASES = [  # (kind, agents, max_neighbors, neighbor_dist m)
    ("open", 1000, 10, 5.0),
    ("open", 200, 1, 5.0),
    ("open", 50, 0, 5.0),
    ("clusters", 1000, 10, 5.0),
    ("clusters", 300, 1, 2.0),
    ("lattice", 400, 10, 2.0),
    ("lattice", 400, 3, 1.5),
    ("lattice", 900, 1, 3.0),
    ("stacked", 200, 10, 1.0),
    ("spread", 300, 10, 5.0),
]


def sorted_neighbours(pos, active, neighbor_dist, max_neighbors):
    """Oracle: per agent, the first ``max_neighbors`` active others by (squared distance, index) inside the range."""
    batch, n = active.shape
    out = {}
    for b in range(batch):
        for i in np.flatnonzero(active[b]):
            with np.errstate(over="ignore", invalid="ignore"):  # non-finite and overflowing positions
                d = (pos[b, i, 0] - pos[b, :, 0]) ** 2 + (pos[b, i, 1] - pos[b, :, 1]) ** 2
            ok = active[b] & (np.arange(n) != i) & (d < neighbor_dist * neighbor_dist)
            j = np.flatnonzero(ok)
            j = j[np.lexsort((j, d[j]))][:max_neighbors]
            out[b, i] = (j, d[j])
    return out


def assert_lists_are(lists, expected, active):
    count, index, dist = lists
    assert (count[~active] == 0).all()
    for (b, i), (j, d) in expected.items():
        assert count[b, i] == len(j), (b, i)
        np.testing.assert_array_equal(index[b, i, : len(j)], j)
        np.testing.assert_array_equal(dist[b, i, : len(j)], d)


@pytest.mark.parametrize("kind, n, max_neighbors, neighbor_dist", CASES)
def test_scan_and_grid_keep_the_least_distance_index_pairs_inside_the_range(kind, n, max_neighbors, neighbor_dist):
    pos, active = crowd(kind, n, seed=n + max_neighbors)
    expected = sorted_neighbours(pos, active, neighbor_dist, max_neighbors)
    assert_lists_are(neighbor_lists(pos, active, neighbor_dist, max_neighbors, SCAN), expected, active)
    assert_lists_are(neighbor_lists(pos, active, neighbor_dist, max_neighbors, GRID), expected, active)


@pytest.mark.parametrize("kind, n, max_neighbors, neighbor_dist", CASES)
def test_grid_and_scan_give_bitwise_equal_velocities(kind, n, max_neighbors, neighbor_dist):
    pos, active = crowd(kind, n, seed=n + max_neighbors)
    rng = np.random.default_rng(n)
    vel = rng.normal(0.0, 1.0, pos.shape)
    pref = rng.normal(0.0, 1.0, pos.shape)
    radius = rng.uniform(0.2, 0.4, active.shape)
    out = {}
    for search in ("scan", "grid"):
        params = OrcaParams(neighbor_dist=neighbor_dist, max_neighbors=max_neighbors, neighbor_search=search)
        out[search] = orca_step(pos, vel, pref, radius, 1.5, active, params=params, return_feasible=True)
    assert np.array_equal(out["scan"][0], out["grid"][0])
    assert np.array_equal(out["scan"][1], out["grid"][1])
    if max_neighbors:  # the neighbours matter: without them the velocities differ
        alone = orca_step(pos, vel, pref, radius, 1.5, active, params=OrcaParams(max_neighbors=0))
        assert not np.array_equal(alone, out["grid"][0])


def test_a_tie_at_the_last_place_goes_to_the_lower_index_even_from_a_later_cell():
    # Agent 0 at the centre, four agents 1 m away. The grid (cells 1.5 m wide from (-1, -1)) visits
    # indices 3 and 4 (its own cell) before 1 and 2, but the scan keeps 1 and 2: the lowest among equals.
    pos = np.array([[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, -1.0], [-1.0, 0.0]]])
    active = np.ones((1, 5), bool)
    for grid_min in (SCAN, GRID):
        count, index, dist = neighbor_lists(pos, active, 1.5, 2, grid_min)
        assert count[0, 0] == 2 and index[0, 0, :2].tolist() == [1, 2] and dist[0, 0, :2].tolist() == [1.0, 1.0]


def test_pairs_just_inside_the_range_are_found_wherever_they_fall_on_the_grid():
    # 5,000 pairs 3 m apart, each pair (1 - 1e-9) x neighbor_dist long, at random offsets along x:
    # cells narrower than the range by 0.1 % would put a few pairs' ends two cells apart.
    rng = np.random.default_rng(0)
    starts = 3.0 * np.arange(5000) + rng.uniform(0.0, 1.0, 5000)
    x = np.stack([starts, starts + (1.0 - 1e-9)], 1).reshape(-1)
    pos = np.stack([x, np.zeros_like(x)], -1)[None]
    count, index, _ = neighbor_lists(pos, np.ones((1, len(x)), bool), 1.0, 10, GRID)
    assert (count == 1).all()
    np.testing.assert_array_equal(index[0, :, 0], np.arange(len(x)) ^ 1)


def test_agents_at_non_finite_positions_are_no_ones_neighbours():
    pos, active = crowd("open", 300, seed=3)
    active[:] = True
    pos[0, 5] = np.nan
    pos[0, 6] = (np.inf, 1.0)
    expected = sorted_neighbours(pos, active, 5.0, 10)
    assert_lists_are(neighbor_lists(pos, active, 5.0, 10, GRID), expected, active)
    far = np.array([[[-1e308, 0.0], [1e308, 0.0], [0.0, 0.0], [1.0, 0.0]]])  # an extent that overflows: scanned
    assert_lists_are(neighbor_lists(far, np.ones((1, 4), bool), 5.0, 10, GRID),
                     sorted_neighbours(far, np.ones((1, 4), bool), 5.0, 10), np.ones((1, 4), bool))


def test_each_search_runs_its_own_kernel_and_the_default_crowd_scans():
    n = AUTO_GRID_MIN_AGENTS
    pos, active = crowd("open", n, seed=1)
    for search, grid in (("scan", False), ("grid", True), ("auto", True)):
        params = OrcaParams(neighbor_search=search)
        assert uses_grid(params, n) is grid
        kernel = orca_batch_kernel(False, grid)
        assert kernel is orca_batch_kernel(False, grid)  # built once, then reused
        orca_step(pos, pos * 0.0, pos * 0.01, 0.3, 1.5, active, params=params)
        compiled = len(kernel.signatures)
        orca_step(pos, pos * 0.0, pos * 0.01, 0.3, 1.5, active, params=params)
        assert len(kernel.signatures) == compiled >= 1
    assert orca_batch_kernel(False, True) is not orca_batch_kernel(False, False)
    assert not uses_grid(OrcaParams(), 7) and AUTO_GRID_MIN_AGENTS > 7  # the default crowd (6 humans + robot) scans
    assert uses_grid(OrcaParams(), AUTO_GRID_MIN_AGENTS)
    assert not uses_grid(OrcaParams(), AUTO_GRID_MIN_AGENTS - 1)
    assert not uses_grid(OrcaParams(neighbor_search="grid", max_neighbors=0), n)


def test_an_unknown_neighbor_search_is_refused_naming_the_choices():
    with pytest.raises(FalconInputError, match="auto, grid, scan") as err:
        OrcaParams(neighbor_search="kdtree")
    assert err.value.field == "orca.neighbor_search"

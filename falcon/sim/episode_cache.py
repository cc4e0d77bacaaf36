"""What a reset needs of each episode, computed once: the goal's geodesic field and the humans' paths.

A reset must not plan. An episode file fixes the goal and every human's
waypoints, so the goal's geodesic field (fast marching, ~10 ms) and the
humans' legs (start -> goal 1 -> goal 2, ~1 ms each) are the same every time
the episode is drawn. :class:`EpisodeCache` prepares them for every episode of
the world when the simulator is built (one progress bar), so a reset only
points a sub-environment at its episode's field and copies the paths
(BENCHMARKS.md "Training throughput": its episode-preparation table, on against off in one run).

The fields live in the rows of one pool (``np.empty``: only the cells written
take memory) so that a step reads all B distances with one fancy index. When
the world's fields need more than ``env.episode_cache_mib`` (a large real
split), the pool holds that much and becomes an LRU cache of episodes -> rows
filled at first use (one INFO line says so); the humans' paths are still
planned once per episode and kept (they are small).
"""

from __future__ import annotations

import logging
import os
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from tqdm.auto import tqdm

log = logging.getLogger(__name__)

_PROGRESS_MIN_EPISODES = 64  # fewer episodes prepare in well under a second: no bar


class EpisodeCache:
    """Goal fields in pool rows (all of them when they fit the budget) and the humans' planned legs.

    Args:
        world: the :class:`~falcon.sim.simulator.SimWorld`.
        num_envs: B (the pool always has a free row beyond the B running episodes).
        budget_mib: most memory the fields may take (MiB).
    """

    def __init__(self, world, num_envs: int, budget_mib: float):
        self.world = world
        shapes = np.array([g.navigable.shape for g in world.navgrids], dtype=np.int64).reshape(-1, 2)
        self.grid_ny, self.grid_nx = shapes[:, 0], shapes[:, 1]
        self.grid_origin = np.stack([np.asarray(g.origin, dtype=np.float64) for g in world.navgrids])
        self.grid_cell = np.array([g.cell for g in world.navgrids], dtype=np.float64)
        cells = shapes[:, 0] * shapes[:, 1]
        n = len(world.episodes)
        field_bytes = 8 * cells[world.episode_scene]
        budget = float(budget_mib) * 2**20
        self.all_fit = bool(field_bytes.sum() <= budget)
        rows = n if self.all_fit else min(n, max(num_envs + 1, int(budget // (8 * cells.max()))))
        if not self.all_fit:
            log.info("the %d episodes' goal fields need %.0f MiB > env.episode_cache_mib=%s: %d kept, "
                     "the others computed when drawn", n, field_bytes.sum() / 2**20, budget_mib, rows)
        self.pool = np.empty((rows, int(cells.max())))
        self._rows: OrderedDict[int, int] = OrderedDict()  # episode index -> pool row, LRU order

    def prepare(self, crowd, humans: bool, max_humans: int, desc: str = "episodes") -> None:
        """Plans every episode's humans (into ``crowd``'s path cache) and computes every field, when they fit.

        The planning (compiled, GIL released) runs in threads, one scene each, while
        this thread computes the fields (fast marching holds the GIL).
        """
        if not self.all_fit:
            return
        world, n = self.world, len(self.world.episodes)
        by_scene: dict[int, list[int]] = {}
        for k, s in enumerate(world.episode_scene.tolist()):
            by_scene.setdefault(s, []).append(k)

        def plan_scene(scene: int) -> None:
            for k in by_scene[scene]:
                waypoints = world.episodes[k].human_waypoints[:max_humans]
                if len(waypoints):
                    crowd.preplan(world.navgrids[scene], waypoints)

        threads = min(len(by_scene), len(os.sched_getaffinity(0))) if humans else 0
        with ThreadPoolExecutor(max(threads, 1)) as pool:
            plans = [pool.submit(plan_scene, s) for s in by_scene] if humans else []
            busy = np.zeros(0, np.int64)
            for k in tqdm(range(n), desc=f"preparing {desc}", unit="episode", leave=False,
                          disable=n < _PROGRESS_MIN_EPISODES):
                self.row(k, busy)
            for done in plans:
                done.result()

    def row(self, episode: int, busy: np.ndarray) -> int:
        """Pool row holding ``episode``'s goal field (computed on first use); ``busy`` rows are not evicted."""
        row = self._rows.get(episode)
        if row is not None:
            self._rows.move_to_end(episode)
            return row
        if len(self._rows) < len(self.pool):
            row = len(self._rows)
        else:  # evict the least recently used field that no sub-environment is running
            taken = set(busy.tolist())
            victim = next(ep for ep, r in self._rows.items() if r not in taken)
            row = self._rows.pop(victim)
        grid = self.world.navgrids[self.world.episode_scene[episode]]
        field = grid.geodesic_field(self.world.episodes[episode].goal)
        self.pool[row, : field.size] = field.ravel()
        self._rows[episode] = row
        return row

    def geodesic(self, rows: np.ndarray, scenes: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """``(n,)`` geodesic distance (m) at ``xy`` ``(n, 2)`` read from pool ``rows``; inf off the grid (NavGrid's cell rule)."""
        nx, ny = self.grid_nx[scenes], self.grid_ny[scenes]
        cell = np.floor((xy - self.grid_origin[scenes]) / self.grid_cell[scenes, None]).astype(np.int64)
        ix, iy = cell[:, 0], cell[:, 1]
        inside = (ix >= 0) & (iy >= 0) & (ix < nx) & (iy < ny)
        flat = np.where(inside, iy * nx + ix, 0)
        return np.where(inside, self.pool[rows, flat], np.inf)

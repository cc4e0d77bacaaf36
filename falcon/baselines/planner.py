"""Grid A* waypoints for B robots at once: plan, follow, replan when the robot slides off.

The path is the 8-connected least-cost cell path on the robot-radius-eroded
navigation grid (diagonal steps cost sqrt 2; a cell whose clearance exceeds the
robot radius by less than ``clearance_margin`` costs up to ``clearance_cost``
more, so the path keeps off walls where there is room), string-pulled to corner
waypoints over the cells with that margin. It is read from a shortest-path tree rooted at the goal
(``skimage.graph.MCP_Geometric``, Dijkstra over the goal's island), built once
per episode goal; every path from a cell to the goal in that tree is optimal,
the same path A* with an admissible heuristic finds, so a replan costs only a
traceback (~1 ms) instead of a new search. Per step and vectorised over the batch:

- the next waypoint is passed once the robot is within ``waypoint_radius``, and
  skipped when the one after it is already in line of sight;
- the path is replanned from the robot's position when the robot is farther than
  ``replan_distance`` from its current segment, when the next waypoint is out of
  sight (the robot slid around a corner), when a forward step made no progress,
  or when the episode (goal) changed.

Line of sight (:mod:`falcon.baselines.sight`) is sampled along the segments at a
fraction of a cell, for all rows in one lookup.
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from skimage.graph import MCP_Geometric

from falcon.baselines.sight import PackedClearance, string_pull
from falcon.errors import FalconInputError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PlannerConfig:
    """Path-following thresholds of the A* waypoint planner."""

    waypoint_radius: float = 0.3  # m, a waypoint is passed within this distance (>= a forward step, so never circled)
    replan_distance: float = 0.5  # m, cross-track distance from the current segment that triggers a replan
    sight_spacing: float = 0.5  # cells between line-of-sight samples along a segment when following
    pull_spacing: float = 0.25  # cells between line-of-sight samples when string-pulling a new path
    tree_cache_size: int = 64  # goal trees kept (one per episode goal)
    clearance_margin: float = 0.15  # m beyond the robot radius the path keeps from obstacles where it can
    clearance_cost: float = 2.0  # extra cost per metre of path on a cell with no margin at all (0 = shortest only)

    def __post_init__(self) -> None:
        if not (isinstance(self.tree_cache_size, int) and self.tree_cache_size >= 1):
            raise FalconInputError(f"must be an integer >= 1, got {self.tree_cache_size!r}", path="planner config",
                                   field="tree_cache_size")
        if not (self.clearance_margin >= 0 and self.clearance_cost >= 0):
            raise FalconInputError(f"clearance_margin and clearance_cost must be >= 0, got {self.clearance_margin!r}, "
                                   f"{self.clearance_cost!r}", path="planner config", field="clearance_margin")
        for name in ("waypoint_radius", "replan_distance", "sight_spacing", "pull_spacing"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise FalconInputError(f"must be a positive number, got {value!r}", path="planner config", field=name)


class GoalTree:
    """Shortest 8-connected paths to one goal from every navigable cell of its island."""

    def __init__(self, grid, goal_xy: np.ndarray, margin: float = 0.0, margin_cost: float = 0.0):
        self.grid = grid
        self.goal = np.asarray(goal_xy, dtype=np.float64).reshape(2)
        self.island = int(grid.island_of(self.goal))
        if self.island == 0:
            self.mcp = None
            return
        shortfall = np.clip((grid.robot_radius + margin - grid.clearance) / max(margin, 1e-9), 0.0, 1.0)
        costs = np.where(grid.islands == self.island, 1.0 + margin_cost * shortfall, np.inf)
        self.mcp = MCP_Geometric(costs, fully_connected=True)
        self.mcp.find_costs([tuple(int(v) for v in grid.world_to_cell(self.goal))])

    def cells_from(self, xy: np.ndarray) -> np.ndarray:
        """``(K, 2)`` world centres of the cells from ``xy``'s cell to the goal's; empty if unreachable."""
        if self.mcp is None or int(self.grid.island_of(xy)) != self.island:
            return np.zeros((0, 2))
        cells = np.asarray(self.mcp.traceback(tuple(int(v) for v in self.grid.world_to_cell(xy))), dtype=np.float64)
        return self.grid.cell_to_world(cells[::-1])


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(N,)`` distance (m) from points ``p`` to segments ``a -> b`` (all ``(N, 2)``)."""
    ab = b - a
    denom = (ab * ab).sum(-1)
    t = np.clip(np.divide(((p - a) * ab).sum(-1), denom, out=np.zeros(len(p)), where=denom > 1e-18), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=-1)


class WaypointPlanner:
    """Per-row A* paths over the scenes' navigation grids and the next waypoint to head for.

    Call :meth:`reset` for rows whose episode starts and :meth:`next_waypoints`
    once per step; call :meth:`invalidate` to force a replan of some rows.
    """

    def __init__(self, navgrids, cfg: PlannerConfig | None = None):
        self.navgrids = list(navgrids)
        self.cfg = cfg or PlannerConfig()
        self.grids = PackedClearance(self.navgrids)
        self.trees: OrderedDict[tuple, GoalTree] = OrderedDict()
        self.num_replans = 0
        self._resize(0)

    def _resize(self, n: int) -> None:
        self.n = n
        self.paths = np.zeros((n, 2, 2))  # (B, K, 2) padded waypoints; row i uses [:length[i]]
        self.length = np.zeros(n, dtype=np.int64)  # 0 = no path yet
        self.index = np.ones(n, dtype=np.int64)  # the waypoint headed for (>= 1)
        self.goal = np.full((n, 2), np.nan)
        self.scene = np.full(n, -1, dtype=np.int64)
        self.unreachable = np.zeros(n, dtype=bool)
        self.stale = np.ones(n, dtype=bool)

    def reset(self, rows: np.ndarray | None = None, n: int | None = None) -> None:
        """Forget the paths of ``rows`` (bool mask; all when None). ``n`` resizes the batch."""
        if n is not None and n != self.n:
            self._resize(n)
        rows = np.ones(self.n, bool) if rows is None else np.asarray(rows, bool).reshape(self.n)
        self.length[rows] = 0
        self.index[rows] = 1
        self.unreachable[rows] = False
        self.stale[rows] = True

    def invalidate(self, rows: np.ndarray) -> None:
        """Replan ``rows`` (bool mask) at the next call."""
        self.stale |= np.asarray(rows, bool).reshape(self.n)

    def tree(self, scene: int, goal: np.ndarray) -> GoalTree:
        """The (cached) shortest-path tree of ``goal`` on grid ``scene``."""
        key = (scene, round(float(goal[0]), 4), round(float(goal[1]), 4))
        tree = self.trees.get(key)
        if tree is None:
            tree = self.trees[key] = GoalTree(self.navgrids[scene], goal, self.cfg.clearance_margin,
                                              self.cfg.clearance_cost)
            if len(self.trees) > self.cfg.tree_cache_size:
                self.trees.popitem(last=False)
        else:
            self.trees.move_to_end(key)
        return tree

    def shortest_path(self, xy: np.ndarray, goal: np.ndarray, scene: int) -> np.ndarray:
        """``(K >= 2, 2)`` waypoints ``xy ... goal`` of an optimal 8-connected path, string-pulled; empty if unreachable."""
        cells = self.tree(scene, goal).cells_from(xy)
        if len(cells) == 0:
            return cells
        points = np.concatenate([xy[None], cells[1:-1], goal[None]]) if len(cells) > 1 else np.stack([xy, goal])
        # Pulled segments keep the margin where there is room, so smoothing does not undo the clearance cost.
        return string_pull(points, scene, self.grids, self.cfg.pull_spacing, self.cfg.clearance_margin)

    def _plan(self, i: int, xy: np.ndarray, goal: np.ndarray, scene: int) -> None:
        path = self.shortest_path(xy, goal, scene)
        self.num_replans += 1
        if len(path) < 2:
            # Off the goal's island (or off the grid): head straight for the goal and let sliding do the rest.
            self.unreachable[i] = len(path) == 0
            path = np.stack([xy, goal])
        else:
            self.unreachable[i] = False
        if len(path) > self.paths.shape[1]:
            grown = np.zeros((self.n, len(path), 2))
            grown[:, : self.paths.shape[1]] = self.paths
            self.paths = grown
        self.paths[i, : len(path)] = path
        self.length[i] = len(path)
        self.index[i] = 1
        self.goal[i] = goal
        self.scene[i] = scene
        self.stale[i] = False

    def next_waypoints(self, xy: np.ndarray, goal: np.ndarray, scene: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The waypoint each robot heads for, ``(B, 2)`` world, and ``(B,)`` True where it is the goal.

        ``xy`` ``(B, 2)`` robot positions, ``goal`` ``(B, 2)``, ``scene`` ``(B,)`` grid indices.
        """
        xy = np.asarray(xy, dtype=np.float64)
        goal = np.asarray(goal, dtype=np.float64)
        scene = np.asarray(scene, dtype=np.int64)
        if len(xy) != self.n:
            self.reset(n=len(xy))
        rows = np.arange(self.n)
        need = self.stale | (self.length == 0) | (self.scene != scene) | ~np.all(np.abs(self.goal - goal) < 1e-4, axis=1)
        for i in np.flatnonzero(need):
            self._plan(i, xy[i], goal[i], int(scene[i]))
        self._advance(xy, scene, np.ones(self.n, bool))
        # Off the path: too far from the current segment, or the target hidden behind an obstacle.
        target = self.paths[rows, self.index]
        prev = self.paths[rows, self.index - 1]
        off = point_segment_distance(xy, prev, target) > self.cfg.replan_distance
        check = np.flatnonzero(~self.unreachable)
        hidden = np.zeros(self.n, bool)
        hidden[check] = ~self.grids.in_sight(scene[check], xy[check], target[check], self.cfg.sight_spacing)
        again = (off | hidden) & ~need
        if again.any():
            for i in np.flatnonzero(again):
                self._plan(i, xy[i], goal[i], int(scene[i]))
            self._advance(xy, scene, again)
            target = self.paths[rows, self.index]
        return target, self.index == self.length - 1

    def _advance(self, xy: np.ndarray, scene: np.ndarray, rows: np.ndarray) -> None:
        """Move the waypoint index of ``rows`` (bool mask) past reached waypoints and up to one in sight."""
        idx = np.arange(self.n)
        last = self.length - 1
        before = self.index.copy()
        # Pass the waypoints already reached (a few at most; each pass is one vector op).
        while True:
            near = rows & (self.index < last) & (
                np.linalg.norm(self.paths[idx, self.index] - xy, axis=1) < self.cfg.waypoint_radius)
            if not near.any():
                break
            self.index += near
        # Skip ahead when the waypoint after the next is already in sight.
        ahead = np.flatnonzero(rows & (self.index < last))
        if len(ahead):
            seen = self.grids.in_sight(scene[ahead], xy[ahead], self.paths[ahead, self.index[ahead] + 1],
                                       self.cfg.sight_spacing)
            self.index[ahead[seen]] += 1
        # The robot sets off for its new waypoint from here: the cross-track check measures from this point.
        moved = np.flatnonzero(self.index != before)
        self.paths[moved, self.index[moved] - 1] = xy[moved]

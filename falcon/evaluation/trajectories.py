"""Robot and human tracks of evaluated episodes, with a crop of the scene's map, for plots.

The recorder keeps one shared buffer of per-step arrays for all B
sub-environments (one append per step, no loop over rows) and slices a row's
episode out of it when that episode ends. A finished track holds:

- ``robot`` ``(T + 1, 3)`` world x, y, yaw from the start to the final pose;
- ``humans`` ``(T + 1, M, 2)`` world positions and ``human_mask`` ``(T + 1, M)``;
- ``goal`` ``(2,)``; ``map`` ``(h, w)`` bool free floor (before erosion) around the
  episode, its corner ``map_origin`` ``(2,)`` and cell side ``map_cell`` (m).
"""

from __future__ import annotations

import numpy as np

# Steps kept in the buffer before the part no running episode needs is dropped.
_TRIM_EVERY = 512


class TrajectoryRecorder:
    """Per-step buffer of B sub-environments' states, sliced into per-episode tracks."""

    def __init__(self, num_envs: int, navgrids: list | None = None, map_margin: float = 1.0):
        self.num_envs = int(num_envs)
        self.navgrids = navgrids
        self.map_margin = float(map_margin)  # m of map kept around the episode's tracks
        self._poses: list[np.ndarray] = []
        self._humans: list[np.ndarray] = []
        self._masks: list[np.ndarray] = []
        self._base = 0  # global step index of buffer entry 0
        self._start = np.zeros(self.num_envs, dtype=np.int64)  # global step index of each row's episode start

    @property
    def _now(self) -> int:
        return self._base + len(self._poses)

    def push(self, poses: np.ndarray, humans: np.ndarray, mask: np.ndarray) -> None:
        """The state of every row before this step: poses (B, 3), human positions (B, M, 2), mask (B, M)."""
        self._poses.append(np.asarray(poses, dtype=np.float32).copy())
        self._humans.append(np.asarray(humans, dtype=np.float32).copy())
        self._masks.append(np.asarray(mask, dtype=bool).copy())

    def finish(self, row: int, final_pose, final_humans, final_mask, goal, scene: int) -> dict[str, np.ndarray]:
        """The track of ``row``'s episode that ended at this step (its final state given)."""
        s = self._start[row] - self._base
        robot = np.concatenate([np.stack([p[row] for p in self._poses[s:]]), np.asarray(final_pose, np.float32)[None]])
        humans = np.concatenate([np.stack([h[row] for h in self._humans[s:]]), np.asarray(final_humans, np.float32)[None]])
        mask = np.concatenate([np.stack([m[row] for m in self._masks[s:]]), np.asarray(final_mask, bool)[None]])
        track = {"robot": robot, "humans": humans, "human_mask": mask, "goal": np.asarray(goal, np.float32)}
        if self.navgrids is not None:
            track.update(self._map_crop(self.navgrids[scene], robot[:, :2], humans[mask], np.asarray(goal)))
        return track

    def restart(self, rows: np.ndarray) -> None:
        """Rows (bool mask) whose new episode starts with the next :meth:`push`."""
        self._start[np.asarray(rows, bool)] = self._now
        oldest = int(self._start.min()) - self._base
        if oldest > _TRIM_EVERY:
            del self._poses[:oldest], self._humans[:oldest], self._masks[:oldest]
            self._base += oldest

    def _map_crop(self, grid, robot_xy: np.ndarray, human_xy: np.ndarray, goal: np.ndarray) -> dict[str, np.ndarray]:
        pts = np.concatenate([robot_xy, human_xy.reshape(-1, 2), goal[None]])
        lo = np.floor((pts.min(0) - self.map_margin - grid.origin) / grid.cell).astype(np.int64)
        hi = np.ceil((pts.max(0) + self.map_margin - grid.origin) / grid.cell).astype(np.int64)
        ny, nx = grid.free.shape
        x0, y0 = max(int(lo[0]), 0), max(int(lo[1]), 0)
        x1, y1 = min(int(hi[0]), nx), min(int(hi[1]), ny)
        return {
            "map": grid.free[y0:y1, x0:x1].copy(),
            "map_origin": (grid.origin + np.array([x0, y0]) * grid.cell).astype(np.float64),
            "map_cell": np.float64(grid.cell),
        }

"""Line of sight on navigation grids, vectorised over many segments and scenes, and string pulling.

:class:`PackedClearance` packs the clearance fields (metres from each cell centre
to the nearest obstacle; 0 on cells that are not navigable) of several grids into
one flat array, so that the points of many segments in different scenes are
looked up in one numpy call. A segment is *in sight* at a required clearance
when every sample along it (a fraction of a cell apart) has at least that much.
"""

from __future__ import annotations

import numpy as np


class PackedClearance:
    """The clearance of the navigable cells of several grids, for vectorised point lookups."""

    def __init__(self, navgrids):
        self.shape = np.array([g.navigable.shape for g in navgrids], dtype=np.int64)
        self.offset = np.concatenate([[0], np.cumsum(self.shape[:, 0] * self.shape[:, 1])[:-1]]).astype(np.int64)
        self.origin = np.stack([np.asarray(g.origin, dtype=np.float64) for g in navgrids])
        self.cell = np.array([g.cell for g in navgrids], dtype=np.float64)
        self.radius = np.array([g.robot_radius for g in navgrids], dtype=np.float64)
        # 0 off the navigable cells; a trailing 0 for points off the grid.
        self.flat = np.concatenate([np.where(g.navigable, g.clearance, 0.0).ravel() for g in navgrids] + [np.zeros(1)])

    def clearance(self, scene: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """``(...)`` metres of clearance under points ``xy (..., 2)`` of grids ``scene (...)`` (0 if not navigable)."""
        rel = (xy - self.origin[scene]) / self.cell[scene][..., None]
        ix = np.floor(rel[..., 0]).astype(np.int64)
        iy = np.floor(rel[..., 1]).astype(np.int64)
        ny, nx = self.shape[scene, 0], self.shape[scene, 1]
        inside = (ix >= 0) & (iy >= 0) & (ix < nx) & (iy < ny)
        return self.flat[np.where(inside, self.offset[scene] + iy * nx + ix, len(self.flat) - 1)]

    def in_sight(self, scene: np.ndarray, a: np.ndarray, b: np.ndarray, spacing_cells: float = 0.5,
                 required: np.ndarray | None = None) -> np.ndarray:
        """``(N,)`` bool: every sample of segment ``a -> b`` (``(N, 2)`` each) has ``required`` (N,) metres
        of clearance (default: navigable, i.e. the robot radius)."""
        if len(a) == 0:
            return np.zeros(0, bool)
        need = self.radius[scene] if required is None else np.asarray(required, dtype=np.float64)
        length = np.linalg.norm(b - a, axis=-1)
        n = np.ceil(length / (self.cell[scene] * spacing_cells)).astype(np.int64) + 1
        t = np.arange(int(n.max()))[None, :] / np.maximum(n - 1, 1)[:, None]
        valid = t <= 1.0
        pts = a[:, None, :] + np.minimum(t, 1.0)[..., None] * (b - a)[:, None, :]
        c = self.clearance(np.broadcast_to(scene[:, None], t.shape), pts)
        return np.all((c >= need[:, None] - 1e-9) & (c > 0) | ~valid, axis=1)


def string_pull(points: np.ndarray, scene: int, grids: PackedClearance, spacing_cells: float, margin: float,
                chunk: int = 32) -> np.ndarray:
    """Greedy line-of-sight smoothing of a navigable polyline ``(K, 2)``; keeps both ends.

    From each kept waypoint the next one is the last point before the first out of
    sight, where a segment must keep ``min(robot radius + margin, the least
    clearance of the points it replaces)`` along its length: it never comes closer
    to an obstacle than the path it shortcuts (in the open, no closer than the
    margin; in a narrow passage, as close as the passage). Candidates are tested
    ``chunk`` at a time in one lookup.
    """
    k = len(points)
    scenes = np.full(k, scene)
    clear = grids.clearance(scenes, points)
    roomy = grids.radius[scene] + margin
    out = [points[0]]
    anchor = 0
    while anchor < k - 1:
        reach = anchor + 1  # the next point is a neighbouring cell: always reachable
        while reach < k - 1:
            cand = np.arange(reach + 1, min(reach + 1 + chunk, k))
            need = np.minimum(roomy, np.minimum.accumulate(clear[anchor:cand[-1] + 1])[cand - anchor])
            seen = grids.in_sight(scenes[: len(cand)], np.repeat(points[anchor][None], len(cand), 0), points[cand],
                                  spacing_cells, need)
            if seen.all():
                reach = int(cand[-1])
                continue
            reach = int(cand[np.argmin(seen)]) - 1
            break
        anchor = reach
        out.append(points[anchor])
    return np.asarray(out)

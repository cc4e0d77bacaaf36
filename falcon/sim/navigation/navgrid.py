"""Navigability grid of a scene: free floor, navigable cells, islands, geodesics.

The grid lies in the project frame's x/y plane (z up, metres). Arrays are
indexed ``[iy, ix]``; cell ``(iy, ix)`` has its centre at
``origin + ((ix + 0.5) * cell, (iy + 0.5) * cell)``.

- ``free``: floor with no geometry between ``min_obstacle_height`` and
  ``robot_height`` above it (see :mod:`falcon.sim.navigation.occupancy`).
- ``navigable``: free cells whose centre is at least ``robot_radius`` from the
  nearest non-free cell (erosion by a disc, through a Euclidean distance
  transform; outside the grid counts as non-free).
- ``islands``: 4-connected components of ``navigable`` (the connectivity the
  fast-marching front travels along, so an island is exactly what a geodesic
  field can reach).

Geodesic fields come from fast marching (``scikit-fmm``, second order), which
follows straight lines at any angle, unlike 8-connected Dijkstra (up to ~8 %
long at 22.5°). Unreachable cells are ``inf``, never a large finite number.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import skfmm
from scipy import ndimage

from falcon.sim.jit_cache import announce_kernel_compilation
from falcon.sim.navigation import grid_paths

log = logging.getLogger(__name__)

# 4-connectivity, the neighbourhood fast marching propagates along.
_FOUR_CONNECTED = ndimage.generate_binary_structure(2, 1)
# Radius (in cells) of the circle around the goal that seeds fast marching;
# inside it the field is the exact Euclidean distance.
_SEED_RADIUS_CELLS = 1.5


@dataclass
class NavGrid:
    """Occupancy and navigability of one floor of a scene (project frame)."""

    free: np.ndarray  # (ny, nx) bool, floor free of obstacles, before erosion
    navigable: np.ndarray  # (ny, nx) bool, after erosion by robot_radius
    origin: np.ndarray  # (2,) world x, y of the grid corner (metres)
    cell: float  # cell side (metres)
    floor_z: float  # floor height in the project frame (metres)
    robot_radius: float  # erosion radius (metres)
    islands: np.ndarray  # (ny, nx) int32 label of navigable islands, 0 = not navigable
    island_areas: np.ndarray  # (n_islands + 1,) m², index 0 unused (0.0)
    clearance: np.ndarray = field(repr=False)  # (ny, nx) float64 metres from cell centre to nearest non-free cell
    _scratch: tuple | None = field(default=None, init=False, repr=False, compare=False)  # A* cost and parent arrays

    @classmethod
    def from_free_mask(
        cls,
        free: np.ndarray,
        origin,
        cell: float,
        robot_radius: float = 0.25,
        floor_z: float = 0.0,
    ) -> NavGrid:
        """Erode ``free`` by ``robot_radius`` (metres) and label the islands."""
        free = np.asarray(free, dtype=bool)
        if free.ndim != 2:
            raise ValueError(f"free mask must be 2-D (ny, nx), got shape {free.shape}")
        if not cell > 0:
            raise ValueError(f"cell must be > 0 metres, got {cell}")
        if robot_radius < 0:
            raise ValueError(f"robot_radius must be >= 0 metres, got {robot_radius}")
        # Pad with one blocked ring so the grid border counts as an obstacle.
        padded = np.pad(free, 1, constant_values=False)
        edt = ndimage.distance_transform_edt(padded)[1:-1, 1:-1]
        # EDT is centre-to-centre; the nearest blocked cell's edge is half a cell closer.
        clearance = np.where(free, (edt - 0.5) * cell, 0.0)
        navigable = free & (clearance >= robot_radius - 1e-9)
        islands, n = ndimage.label(navigable, structure=_FOUR_CONNECTED)
        counts = np.bincount(islands.ravel(), minlength=n + 1).astype(np.float64)
        counts[0] = 0.0
        return cls(
            free=free,
            navigable=navigable,
            origin=np.asarray(origin, dtype=np.float64).reshape(2),
            cell=float(cell),
            floor_z=float(floor_z),
            robot_radius=float(robot_radius),
            islands=islands.astype(np.int32),
            island_areas=counts * cell * cell,
            clearance=clearance,
        )

    # --- geometry ------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)``."""
        return self.free.shape

    @property
    def navigable_area_m2(self) -> float:
        """Area of navigable cells (m²)."""
        return float(self.navigable.sum()) * self.cell**2

    @property
    def free_area_m2(self) -> float:
        """Area of free floor cells before erosion (m²)."""
        return float(self.free.sum()) * self.cell**2

    @property
    def num_islands(self) -> int:
        """Number of navigable islands."""
        return len(self.island_areas) - 1

    def world_to_cell(self, xy) -> np.ndarray:
        """``(..., 2)`` world x, y -> ``(..., 2)`` int64 ``[iy, ix]`` (may lie off the grid)."""
        xy = np.asarray(xy, dtype=np.float64)
        ixy = np.floor((xy - self.origin) / self.cell).astype(np.int64)
        return ixy[..., ::-1].copy()

    def cell_to_world(self, iyx) -> np.ndarray:
        """``(..., 2)`` ``[iy, ix]`` -> ``(..., 2)`` world x, y of the cell centres."""
        iyx = np.asarray(iyx, dtype=np.float64)
        return self.origin + (iyx[..., ::-1] + 0.5) * self.cell

    def _lookup(self, grid: np.ndarray, xy, off_value):
        iyx = self.world_to_cell(xy)
        iy, ix = iyx[..., 0], iyx[..., 1]
        ny, nx = self.shape
        inside = (iy >= 0) & (iy < ny) & (ix >= 0) & (ix < nx)
        out = np.full(iy.shape, off_value, dtype=grid.dtype)
        out[inside] = grid[iy[inside], ix[inside]]
        return out

    def is_navigable(self, xy) -> np.ndarray:
        """``(...)`` bool: the cell under each world point is navigable (False off the grid)."""
        return self._lookup(self.navigable, xy, False)

    def island_of(self, xy) -> np.ndarray:
        """``(...)`` int island label under each world point (0 = not navigable / off the grid)."""
        return self._lookup(self.islands, xy, 0).astype(np.int64)

    # --- geodesics -----------------------------------------------------------------
    def geodesic_field(self, goal_xy) -> np.ndarray:
        """Geodesic distance (m) from every cell centre to ``goal_xy`` over navigable cells.

        Returns ``(ny, nx)`` float64; ``inf`` on non-navigable cells and on cells of
        other islands. Raises ``ValueError`` when the goal is not navigable.
        """
        goal_xy = np.asarray(goal_xy, dtype=np.float64).reshape(2)
        if not self.is_navigable(goal_xy):
            raise ValueError(f"goal {goal_xy.tolist()} is not on a navigable cell")
        ny, nx = self.shape
        xs = self.origin[0] + (np.arange(nx) + 0.5) * self.cell
        ys = self.origin[1] + (np.arange(ny) + 0.5) * self.cell
        euclid = np.hypot(xs[None, :] - goal_xy[0], ys[:, None] - goal_xy[1])
        r0 = _SEED_RADIUS_CELLS * self.cell
        phi = np.ma.MaskedArray(euclid - r0, mask=~self.navigable)
        out = np.full(self.shape, np.inf)
        # The goal's cell centre is within r0 (> half a diagonal), so the seed
        # circle always has a navigable inside; without an outside there is no front.
        if np.any(self.navigable & (euclid > r0)):
            dist = skfmm.distance(phi, dx=self.cell)
            out = np.ma.filled(dist.astype(np.float64), np.inf) + r0
        inside = self.navigable & (euclid <= r0)
        out[inside] = euclid[inside]
        out[~self.navigable] = np.inf
        return out

    def geodesic_distance(self, field: np.ndarray, xy) -> np.ndarray:
        """``(...)`` geodesic distance (m) read from ``field`` at world points; ``inf`` off the grid."""
        return self._lookup(np.asarray(field, dtype=np.float64), xy, np.inf)

    def shortest_path(self, start_xy, goal_xy) -> np.ndarray:
        """``(K, 2)`` world waypoints ``start ... goal`` of a shortest navigable path.

        An 8-connected A* cell path over the start's island (a diagonal step
        only where both cells beside it are free, so it never cuts a blocked
        corner) is string-pulled: a waypoint is dropped whenever the straight
        segment that replaces it crosses only navigable cells. Both run compiled
        (:mod:`~falcon.sim.navigation.grid_paths`). Every waypoint and every
        segment between consecutive waypoints lies on navigable cells. Returns an
        empty ``(0, 2)`` array when start and goal are not both navigable on the
        same island (unreachable).
        """
        announce_kernel_compilation()  # (a cold numba cache compiles the planner here: say so)
        start_xy = np.asarray(start_xy, dtype=np.float64).reshape(2)
        goal_xy = np.asarray(goal_xy, dtype=np.float64).reshape(2)
        isl = self.island_of(np.stack([start_xy, goal_xy]))
        if isl[0] == 0 or isl[0] != isl[1]:
            return np.zeros((0, 2))
        (sy, sx), (gy, gx) = self.world_to_cell(start_xy).tolist(), self.world_to_cell(goal_xy).tolist()
        if (sy, sx) == (gy, gx):
            return np.stack([start_xy, goal_xy])
        if self._scratch is None:  # (one pair per grid, handed back reset by every search)
            self._scratch = (np.full(self.islands.size, np.inf), np.full(self.islands.size, -1, np.int64))
        cells = grid_paths.astar_cells(self.islands, int(isl[0]), sy, sx, gy, gx, *self._scratch)
        points = self.cell_to_world(cells.astype(np.float64))
        points[0], points[-1] = start_xy, goal_xy
        return grid_paths.string_pull(points, self.navigable, float(self.origin[0]), float(self.origin[1]), self.cell)

    def path_length(self, path: np.ndarray) -> float:
        """Length (m) of a polyline ``(K, 2)``; ``inf`` for an empty (unreachable) path."""
        path = np.asarray(path, dtype=np.float64)
        if len(path) == 0:
            return float("inf")
        return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())

    def segment_is_navigable(self, a, b) -> bool:
        """True when every cell the segment ``a -> b`` passes through is navigable.

        Exact cell traversal: the segment is cut where it crosses grid lines and
        the cell holding each piece's midpoint is tested.
        """
        a = np.asarray(a, dtype=np.float64).reshape(2)
        b = np.asarray(b, dtype=np.float64).reshape(2)
        return bool(grid_paths.segment_clear(self.navigable, float(self.origin[0]), float(self.origin[1]), self.cell,
                                             a[0], a[1], b[0], b[1]))

    # --- sampling ------------------------------------------------------------------
    def sample_navigable(self, rng: np.random.Generator, n: int, clearance: float = 0.0, island: int | None = None) -> np.ndarray:
        """``(n, 2)`` world points drawn uniformly over navigable cells.

        ``clearance``: minimum distance (m) from the cell centre to the nearest
        non-free cell (obstacle), on top of being navigable. ``island``: island
        label to sample from (``None`` = any). Points are uniform within their
        cell, so each lies on the cell that passed the test. Raises
        ``ValueError`` when no cell qualifies.
        """
        ok = self.navigable & (self.clearance >= clearance - 1e-9)
        if island is not None:
            ok &= self.islands == int(island)
        flat = np.flatnonzero(ok)
        if len(flat) == 0:
            raise ValueError(f"no navigable cell with clearance >= {clearance} m on island {island}")
        pick = flat[rng.integers(0, len(flat), size=int(n))]
        iy, ix = np.unravel_index(pick, self.shape)
        jitter = rng.random((int(n), 2))
        return self.origin + (np.stack([ix, iy], axis=-1) + jitter) * self.cell

    def largest_island(self) -> int:
        """Label of the island with the largest area (0 when nothing is navigable)."""
        return int(np.argmax(self.island_areas)) if self.num_islands else 0


def build_navgrid(
    mesh,
    cell: float = 0.05,
    robot_radius: float = 0.25,
    robot_height: float = 1.5,
    min_obstacle_height: float = 0.1,
    max_cells: int | None = None,
) -> NavGrid:
    """Navigation grid of a mesh in the project frame (z up, metres).

    ``mesh``: a ``trimesh.Trimesh`` or a :class:`falcon.sim.scenes.scene.Scene`.
    ``cell``: grid cell side (m). ``robot_radius``: erosion radius (m).
    ``robot_height``: top of the obstacle band above the floor (m; taller than
    the 1.25 m camera so the robot never drives under a table top).
    ``min_obstacle_height``: bottom of the obstacle band (m); lower bumps are floor.
    ``max_cells``: largest grid to build (cells); None for
    :data:`falcon.sim.navigation.occupancy.MAX_GRID_CELLS`.
    Raises :class:`~falcon.errors.FalconInputError` for a mesh without a floor
    or one whose grid would exceed ``max_cells`` (checked before allocating).
    """
    from falcon.sim.navigation.occupancy import free_mask_from_mesh

    source = getattr(mesh, "source", None) or getattr(mesh, "name", None)
    tri = getattr(mesh, "mesh", mesh)
    free, origin, floor_z = free_mask_from_mesh(
        tri,
        cell=cell,
        robot_height=robot_height,
        min_obstacle_height=min_obstacle_height,
        source=source,
        max_cells=max_cells,
    )
    grid = NavGrid.from_free_mask(free, origin, cell, robot_radius=robot_radius, floor_z=floor_z)
    log.debug("navgrid %s: %d x %d cells, free %.1f m², navigable %.1f m², %d islands",
              source, *grid.shape, grid.free_area_m2, grid.navigable_area_m2, grid.num_islands)
    return grid

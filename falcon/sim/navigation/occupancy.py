"""Free-floor mask of a triangle mesh (project frame: z up, metres).

A cell is free when it has floor under it and no geometry in the obstacle band
``[floor_z + min_obstacle_height, floor_z + robot_height]`` above it. Three
cheap tests, each catching what the others miss:

1. a vertical ray cast **down** from the band top (embree) must first hit an
   up-facing surface within ``min_obstacle_height`` of the floor (catches table
   tops and furniture tops in the band, holes and the outside of the scene);
2. a ray cast **up** from the band top must not first hit a surface facing up,
   i.e. from behind (the cell is inside a closed volume taller than the band:
   walls, columns, wardrobes);
3. horizontal slices of the mesh every ``slice_spacing`` metres through the
   band, rasterised as line segments (catches thin vertical surfaces such as
   the single-sided walls of scans, which vertical rays never hit).

The floor is the lowest large up-facing horizontal surface.

A grid is sized from the mesh bounds; one past ``max_cells`` cells (default
:data:`MAX_GRID_CELLS`) is refused before anything is allocated, so a mesh in
the wrong units (20 km across) gets one clear error, not a MemoryError.
"""

from __future__ import annotations

import numpy as np
import trimesh

from falcon.errors import FalconInputError

# An up-facing floor face is tilted at most this much from horizontal (cos 15°).
_FLOOR_NORMAL_Z = 0.966
# Tiny offset of the ray origins from cell centres so rays never run exactly
# along a triangle edge of an axis-aligned floor (embree may slip through).
_RAY_JITTER = np.array([1.3e-5, 0.7e-5])

# Largest grid built without asking (cells): 200 M cells is a ~700 m square at
# 5 cm, far beyond a building scan (HM3D/MP3D scenes are tens of metres across).
# Pass ``max_cells`` (or set this attribute) to allow more; None means this value.
MAX_GRID_CELLS = 200_000_000
# Peak memory of building one grid cell (bytes): ray origins and directions,
# hit arrays, masks and the NavGrid fields (measured ~170 B on a 40 m floor).
BUILD_BYTES_PER_CELL = 170


def detect_floor_z(mesh: trimesh.Trimesh, bin_height: float = 0.1, min_floor_area_m2: float = 1.0,
                   source=None) -> float:
    """Height (m) of the lowest large up-facing horizontal surface.

    Up-facing faces are binned by height in ``bin_height`` slabs; the floor is
    the lowest slab holding at least ``min_floor_area_m2`` and a quarter of the
    largest slab's area. Raises :class:`FalconInputError` when there is none.
    """
    normals = mesh.face_normals
    up = normals[:, 2] >= _FLOOR_NORMAL_Z
    areas = mesh.area_faces[up]
    heights = mesh.triangles_center[up, 2]
    if areas.sum() < min_floor_area_m2:
        raise FalconInputError(
            f"no floor: the mesh has {areas.sum():.2f} m² of up-facing horizontal surface, "
            f"need >= {min_floor_area_m2} m² (is the up axis right? try --up y or --up z)",
            path=source,
        )
    lo = heights.min()
    bins = np.floor((heights - lo) / bin_height).astype(np.int64)
    per_bin = np.bincount(bins, weights=areas)
    big = np.flatnonzero(per_bin >= max(min_floor_area_m2, 0.25 * per_bin.max()))
    first = big[0]
    sel = (bins >= first - 1) & (bins <= first + 1)
    # Area-weighted median height of the floor slab and its neighbours.
    order = np.argsort(heights[sel])
    cum = np.cumsum(areas[sel][order])
    return float(heights[sel][order][np.searchsorted(cum, cum[-1] / 2)])


def grid_frame(bounds_xy: np.ndarray, cell: float) -> tuple[np.ndarray, tuple[int, int]]:
    """Grid origin (x, y) and shape (ny, nx) covering ``bounds_xy`` with a one-cell margin."""
    origin = np.floor(bounds_xy[0] / cell) * cell - cell
    n = np.ceil((bounds_xy[1] - origin) / cell) + 1  # float: a huge extent must not wrap around int64
    return origin, (int(n[1]), int(n[0]))


def check_grid_size(shape: tuple[int, ...], cell: float, source=None, max_cells: int | None = None,
                    what: str = "navigation grid") -> None:
    """Raise :class:`FalconInputError` when a grid of ``shape`` cells exceeds ``max_cells``.

    ``max_cells``: the limit in cells; None means :data:`MAX_GRID_CELLS`.
    Called with the shape only, before the grid is allocated.
    """
    limit = MAX_GRID_CELLS if max_cells is None else int(max_cells)
    cells = 1
    for n in shape:
        cells *= int(n)  # Python ints: no overflow for absurd shapes
    if cells > limit:
        dims = " x ".join(str(int(n)) for n in shape[::-1])
        raise FalconInputError(
            f"the {what} would be {dims} cells of {cell:g} m = {cells:,} cells "
            f"(~{_human_bytes(cells * BUILD_BYTES_PER_CELL)} to build), over the limit of {limit:,} cells "
            "(is the scene in the wrong units or scale? else use a coarser cell or raise max_cells)",
            path=source)


def _human_bytes(n: float) -> str:
    units = ("B", "KiB", "MiB", "GiB", "TiB")
    power = 0
    while n >= 1024 and power < len(units) - 1:
        n, power = n / 1024, power + 1
    return f"{n:.3g} {units[power]}"


def free_mask_from_mesh(
    mesh: trimesh.Trimesh,
    cell: float = 0.05,
    robot_height: float = 1.5,
    min_obstacle_height: float = 0.1,
    slice_spacing: float = 0.1,
    min_floor_area_m2: float = 1.0,
    source=None,
    max_cells: int | None = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    """``(free (ny, nx) bool, origin (2,), floor_z)`` of ``mesh``.

    ``cell``: grid cell (m). ``robot_height``/``min_obstacle_height``: the
    obstacle band above the floor (m). ``slice_spacing``: vertical distance (m)
    between horizontal slices through the band. ``min_floor_area_m2``: smallest
    horizontal surface that counts as a floor. ``max_cells``: largest grid
    (cells) to build, None for :data:`MAX_GRID_CELLS`.
    """
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise FalconInputError("the mesh is empty (no triangles)", path=source)
    if not (0 <= min_obstacle_height < robot_height):
        raise ValueError(f"need 0 <= min_obstacle_height ({min_obstacle_height}) < robot_height ({robot_height})")
    if not (np.isfinite(cell) and cell > 0):
        raise FalconInputError(f"cell must be a positive length in metres, got {cell}", path=source, field="cell")
    bounds = mesh.bounds
    if not np.isfinite(bounds).all():
        raise FalconInputError("the mesh has non-finite vertex coordinates (NaN or inf)", path=source)
    origin, (ny, nx) = grid_frame(bounds[:, :2], cell)
    check_grid_size((ny, nx), cell, source=source, max_cells=max_cells)
    floor_z = detect_floor_z(mesh, bin_height=max(min_obstacle_height, cell),
                             min_floor_area_m2=min_floor_area_m2, source=source)
    top = floor_z + robot_height
    xs = origin[0] + (np.arange(nx) + 0.5) * cell + _RAY_JITTER[0]
    ys = origin[1] + (np.arange(ny) + 0.5) * cell + _RAY_JITTER[1]
    gx, gy = np.meshgrid(xs, ys)
    origins = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, top)])

    normals_z = mesh.face_normals[:, 2]
    down_tri = mesh.ray.intersects_first(origins, np.tile([0.0, 0.0, -1.0], (len(origins), 1)))
    hit = down_tri >= 0
    hit_z = np.full(len(origins), -np.inf)
    hit_z[hit] = _plane_height(mesh, down_tri[hit], origins[hit, :2])
    floor_ok = (hit & (normals_z[np.maximum(down_tri, 0)] > 0)
                & (np.abs(hit_z - floor_z) <= min_obstacle_height))

    up_tri = mesh.ray.intersects_first(origins, np.tile([0.0, 0.0, 1.0], (len(origins), 1)))
    inside = (up_tri >= 0) & (normals_z[np.maximum(up_tri, 0)] > 0)

    free = (floor_ok & ~inside).reshape(ny, nx)
    heights = floor_z + np.arange(min_obstacle_height, robot_height + 1e-9, slice_spacing)
    heights = np.append(heights[heights < top], top)
    segments, normals = slice_segments(mesh.triangles, mesh.face_normals, heights + 1.1e-6)  # off vertex heights
    # Vertical faces give the same segment in every slice: rasterise each once.
    key = np.round(np.concatenate([segments.reshape(-1, 4), normals], axis=1), 6)
    _, first = np.unique(key, axis=0, return_index=True)
    segments, normals = segments[first], normals[first]
    free &= ~rasterise_segments(segments, normals, origin, cell, (ny, nx))
    return free, origin, floor_z


def _plane_height(mesh: trimesh.Trimesh, tri: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Height where the vertical line through ``xy`` meets the plane of each triangle."""
    n = mesh.face_normals[tri]
    p0 = mesh.triangles[tri, 0]
    nz = np.where(np.abs(n[:, 2]) < 1e-9, 1e-9, n[:, 2])
    # A vertical face hit on its edge: report its lowest vertex (an obstacle, never floor).
    z = p0[:, 2] - (n[:, 0] * (xy[:, 0] - p0[:, 0]) + n[:, 1] * (xy[:, 1] - p0[:, 1])) / nz
    vertical = np.abs(n[:, 2]) < 1e-6
    z[vertical] = np.inf
    return z


def slice_segments(triangles: np.ndarray, face_normals: np.ndarray, heights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where the planes ``z = h`` cut the triangles ``(F, 3, 3)``.

    Returns ``(S, 2, 2)`` x, y segments and ``(S, 2)`` x, y of their faces' normals.
    """
    out, out_n = [], []
    zmin = triangles[:, :, 2].min(axis=1)
    zmax = triangles[:, :, 2].max(axis=1)
    for h in heights:
        cut = (zmin < h) & (zmax > h)
        tri = triangles[cut]
        if len(tri) == 0:
            continue
        a = tri
        b = np.roll(tri, -1, axis=1)  # edges (0,1), (1,2), (2,0)
        za, zb = a[:, :, 2] - h, b[:, :, 2] - h
        crosses = (za * zb) < 0
        t = np.where(crosses, za / np.where(crosses, za - zb, 1.0), 0.0)
        pts = a[:, :, :2] + t[..., None] * (b[:, :, :2] - a[:, :, :2])
        two = crosses.sum(axis=1) == 2
        # The two crossing edges of each cut triangle, in edge order.
        idx = np.argsort(~crosses[two], axis=1, kind="stable")[:, :2]
        rows = np.arange(two.sum())[:, None]
        out.append(pts[two][rows, idx])
        out_n.append(face_normals[cut][two, :2])
    if not out:
        return np.zeros((0, 2, 2)), np.zeros((0, 2))
    return np.concatenate(out), np.concatenate(out_n)


def rasterise_segments(segments: np.ndarray, normals: np.ndarray, origin: np.ndarray, cell: float,
                       shape: tuple[int, int]) -> np.ndarray:
    """``(ny, nx)`` bool: cells touched by the segments (sampled every quarter cell).

    Samples move a hair against their face's normal, into the solid: a box face
    lying exactly on a grid line then marks the cell inside the box, not the
    free cell beside it.
    """
    mask = np.zeros(shape, dtype=bool)
    if len(segments) == 0:
        return mask
    p0, p1 = segments[:, 0], segments[:, 1]
    length = np.linalg.norm(p1 - p0, axis=1)
    # Ends pulled in by a hair too: a box corner on a grid vertex marks only the box's cell.
    pull = (np.minimum(1e-3 * cell, length / 2) / np.maximum(length, 1e-12))[:, None] * (p1 - p0)
    p0, p1 = p0 + pull, p1 - pull
    n = np.ceil(length / (0.25 * cell)).astype(np.int64) + 1
    seg = np.repeat(np.arange(len(segments)), n)
    start = np.repeat(np.cumsum(n) - n, n)
    t = (np.arange(n.sum()) - start) / np.maximum(np.repeat(n, n) - 1, 1)
    nrm = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    pts = p0[seg] + t[:, None] * (p1[seg] - p0[seg]) - (1e-3 * cell) * nrm[seg]
    ij = np.floor((pts - origin) / cell).astype(np.int64)
    ok = (ij[:, 0] >= 0) & (ij[:, 0] < shape[1]) & (ij[:, 1] >= 0) & (ij[:, 1] < shape[0])
    mask[ij[ok, 1], ij[ok, 0]] = True
    return mask

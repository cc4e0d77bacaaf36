"""Scenes built from top-down navigability maps (e.g. Habitat's ``*_topdown_islands.npy``).

A map is a 2-D array indexed ``[row, col]`` = ``[iy, ix]`` in the project
frame, one cell = ``cell`` metres, with its corner at the origin. Integer maps
follow Habitat's island convention: ``-1`` blocked, ``>= 0`` navigable (the
island index); boolean maps are ``True`` where navigable. Blocked cells are
extruded into walls on a floor slab; runs of blocked cells become one box
(merged across rows when they line up), so the mesh stays small.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from falcon.sim.navigation.occupancy import check_grid_size
from falcon.sim.scenes.boxes import boxes_mesh
from falcon.sim.scenes.scene import Scene
from falcon.errors import FalconInputError

FLOOR_THICKNESS = 0.1  # m, slab under the map, top at z = 0


def navigable_from_map(grid: np.ndarray, source=None) -> np.ndarray:
    """``(ny, nx)`` bool navigable cells of a map; FalconInputError for a map that is not one."""
    grid = np.asarray(grid)
    if grid.dtype == bool:
        nav = grid
    elif np.issubdtype(grid.dtype, np.integer):
        if grid.size and grid.min() < -1:
            raise FalconInputError(f"values must be -1 (blocked) or >= 0 (navigable island), found {int(grid.min())}",
                                   path=source)
        nav = grid >= 0
    else:
        raise FalconInputError(f"a top-down map must have an integer (-1 blocked, >= 0 navigable) or bool dtype, "
                               f"got {grid.dtype}", path=source)
    if grid.ndim != 2 or min(grid.shape) == 0:
        raise FalconInputError(f"a top-down map must be a non-empty 2-D array, got shape {grid.shape}", path=source)
    if not nav.any():
        raise FalconInputError("the top-down map has no navigable cell", path=source)
    return nav


def blocked_rectangles(blocked: np.ndarray) -> np.ndarray:
    """``(R, 4)`` int ``[iy0, ix0, iy1, ix1)`` rectangles covering the True cells exactly, without overlap.

    Runs of True cells in each row are merged with identical runs of the rows below.
    """
    rects = []
    open_runs: dict[tuple[int, int], int] = {}  # (ix0, ix1) -> first row
    ny = blocked.shape[0]
    for iy in range(ny + 1):
        runs = set()
        if iy < ny:
            row = np.concatenate([[False], blocked[iy], [False]]).astype(np.int8)
            edges = np.flatnonzero(np.diff(row))
            runs = {(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])}
        for run in list(open_runs):
            if run not in runs:
                rects.append((open_runs.pop(run), run[0], iy, run[1]))
        for run in runs:
            open_runs.setdefault(run, iy)
    return np.asarray(rects, dtype=np.int64).reshape(-1, 4)


def scene_from_topdown(grid: np.ndarray, cell: float = 0.1, wall_height: float = 2.5, name: str = "topdown",
                       source: Path | None = None, max_cells: int | None = None) -> Scene:
    """Extrude the blocked cells of a top-down map into ``wall_height`` m walls on a floor.

    ``cell``: map cell side (m). The floor slab spans the whole map; its top is z = 0.
    ``max_cells``: largest map (cells); None for
    :data:`falcon.sim.navigation.occupancy.MAX_GRID_CELLS`.
    """
    if not (np.isfinite(cell) and cell > 0):
        raise FalconInputError(f"cell must be a positive length in metres, got {cell}", path=source, field="cell")
    if not (np.isfinite(wall_height) and wall_height > 0):
        raise FalconInputError(f"wall_height must be positive (m), got {wall_height}", path=source, field="wall_height")
    if np.ndim(grid) == 2:
        check_grid_size(np.shape(grid), cell, source=source, max_cells=max_cells, what="top-down map")
    nav = navigable_from_map(grid, source)
    ny, nx = nav.shape
    rects = blocked_rectangles(~nav).astype(np.float64) * cell
    lo = np.concatenate([[[0.0, 0.0, -FLOOR_THICKNESS]], np.column_stack([rects[:, 1], rects[:, 0], np.zeros(len(rects))])])
    hi = np.concatenate([[[nx * cell, ny * cell, 0.0]], np.column_stack([rects[:, 3], rects[:, 2], np.full(len(rects), wall_height)])])
    mesh = boxes_mesh(lo, hi)
    meta = {
        "source_kind": "topdown",
        "map_cell_m": float(cell),
        "map_shape": [int(ny), int(nx)],
        "map_navigable_area_m2": round(float(nav.sum()) * cell * cell, 4),
        "wall_height_m": float(wall_height),
    }
    return Scene(mesh=mesh, name=name, source=source, to_project=np.eye(4), meta=meta)


def load_topdown(path, cell: float = 0.1, wall_height: float = 2.5, max_cells: int | None = None) -> Scene:
    """Read a ``.npy`` top-down map and extrude it (see :func:`scene_from_topdown`).

    A map over ``max_cells`` cells is refused from its header, before its data is read.
    """
    path = Path(path)
    if not path.is_file():
        raise FalconInputError("file not found", path=path)
    try:
        grid = np.load(path, mmap_mode="r", allow_pickle=False)  # maps the file: its size is checked before reading
    except Exception as err:  # a corrupt header raises many types (ValueError, SyntaxError, tokenize.TokenError)
        reason = " ".join(str(err).split())[:300]  # one line: some numpy messages span several
        raise FalconInputError(f"cannot read the top-down map ({type(err).__name__}: {reason})", path=path) from err
    if np.ndim(grid) == 2:
        check_grid_size(np.shape(grid), cell, source=path, max_cells=max_cells, what="top-down map")
    grid = np.array(grid)
    return scene_from_topdown(grid, cell=cell, wall_height=wall_height, name=path.stem, source=path,
                              max_cells=max_cells)

"""Static ORCA obstacles in RVO2's convention, and their conversion from an occupancy grid.

Convention (RVO2 ``addObstacle``): an obstacle is a vertex list ``(K, 2)``;
counter-clockwise for a solid obstacle, clockwise for an enclosing boundary
(free space inside), two vertices for a two-sided segment. Equivalently: free
space lies on the *right* of every directed edge. Each vertex ``v`` starts the
edge ``v -> next[v]``; a vertex is convex when the boundary turns left there
(``leftOf(prev, v, next) >= 0``), two-vertex segments being convex at both ends.

:class:`ObstacleSet` holds one scene's obstacles as flat arrays
(``point, unit_dir, next, prev, convex``) plus RVO2's obstacle k-d tree, which
finds an agent's obstacle neighbours (in RVO2's order) without scanning the scene. :class:`ObstaclePack`
concatenates several sets (CSR offsets) so that one numba call can step
sub-environments that live in different scenes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from falcon.errors import FalconInputError

# RVO2's tolerance when classifying an edge against another edge's supporting line.
_RVO_EPSILON = 1e-5


def _left_of(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """RVO2 ``leftOf(a, b, c) = det(a - c, b - a)``: > 0 when ``c`` is left of ``a -> b``."""
    u = a - c
    v = b - a
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


@dataclass(frozen=True, eq=False)
class ObstacleSet:
    """One scene's ORCA obstacles: flat RVO2 vertex arrays and an edge bucket grid.

    Build with :meth:`from_polygons`. ``V`` vertices (= directed edges).
    """

    point: np.ndarray  # (V, 2) float64, metres
    unit_dir: np.ndarray  # (V, 2) unit direction of edge v -> next[v]
    next: np.ndarray  # (V,) int64
    prev: np.ndarray  # (V,) int64
    convex: np.ndarray  # (V,) bool
    node_vertex: np.ndarray  # (T,) int64 splitting edge (start vertex) of each k-d tree node, pre-order
    node_left: np.ndarray  # (T,) int64 child node on the splitting edge's left, -1 = none
    node_right: np.ndarray  # (T,) int64 child node on its right, -1 = none
    node_box: np.ndarray  # (T, 4) float64 (min x, min y, max x, max y) of the edges in the node's subtree
    node_edge: np.ndarray  # (T, 5) float64 the node's edge: start x, y, end x, y, squared length

    @property
    def n_vertices(self) -> int:
        return int(self.point.shape[0])

    @classmethod
    def from_polygons(cls, polygons: Sequence[np.ndarray]) -> ObstacleSet:
        """Build from RVO2 polygons (each ``(K >= 2, 2)``, free space on the right of its edges).

        Builds RVO2's obstacle k-d tree, which cuts edges that straddle another
        edge's supporting line; ORCA lines are built per (cut) edge and obstacle
        neighbours are found (and ordered) by walking this tree, as in RVO2.
        """
        pts, nxt, prv, unit, cvx = [], [], [], [], []
        base = 0
        for k, poly in enumerate(polygons):
            poly = np.asarray(poly, dtype=np.float64)
            if poly.ndim != 2 or poly.shape[1] != 2 or poly.shape[0] < 2 or not np.isfinite(poly).all():
                raise FalconInputError(
                    f"polygon {k} must be a finite (K >= 2, 2) vertex array, got shape {poly.shape}",
                    field="obstacles",
                )
            n = poly.shape[0]
            following = np.roll(poly, -1, axis=0)
            edge = following - poly
            length = np.linalg.norm(edge, axis=1)
            if (length <= 0).any():
                raise FalconInputError(f"polygon {k} repeats a vertex (zero-length edge)", field="obstacles")
            idx = np.arange(n)
            pts.append(poly)
            nxt.append(base + (idx + 1) % n)
            prv.append(base + (idx - 1) % n)
            unit.append(edge / length[:, None])
            if n == 2:
                cvx.append(np.ones(2, dtype=bool))
            else:
                cvx.append(_left_of(np.roll(poly, 1, axis=0), poly, following) >= 0.0)
            base += n
        if base == 0:
            empty_i = np.zeros(0, np.int64)
            return cls(np.zeros((0, 2)), np.zeros((0, 2)), empty_i, empty_i, np.zeros(0, bool), empty_i, empty_i,
                       empty_i, np.zeros((0, 4)), np.zeros((0, 5)))
        arrays = (
            np.concatenate(pts),
            np.concatenate(unit),
            np.concatenate(nxt).astype(np.int64),
            np.concatenate(prv).astype(np.int64),
            np.concatenate(cvx),
        )
        return cls(*_build_tree(*arrays))

    def polygons(self) -> list[np.ndarray]:
        """The vertex loops (after any RVO2 splits), each in RVO2 order."""
        seen = np.zeros(self.n_vertices, dtype=bool)
        loops = []
        for v0 in range(self.n_vertices):
            if seen[v0]:
                continue
            loop, v = [], v0
            while not seen[v]:
                seen[v] = True
                loop.append(v)
                v = int(self.next[v])
            loops.append(self.point[loop])
        return loops


def _build_tree(point, unit_dir, next_, prev, convex):
    """RVO2's ``buildObstacleTreeRecursive``: pick splitting edges, cut edges that straddle them.

    Returns the (cut) vertex arrays and the tree in pre-order. The traversal is
    RVO2's (pre-order, left subtree first), so cuts happen in the same order on
    the same pieces and the tree is the same.
    """
    cap = max(16, 4 * point.shape[0])
    P = np.zeros((cap, 2))
    U = np.zeros((cap, 2))
    N = np.zeros(cap, np.int64)
    R = np.zeros(cap, np.int64)
    C = np.zeros(cap, bool)
    n = point.shape[0]
    P[:n], U[:n], N[:n], R[:n], C[:n] = point, unit_dir, next_, prev, convex
    node_vertex, node_left, node_right = [], [], []
    stack = [(np.arange(n), -1, 0)]  # (edges, parent node, 0 = left child / 1 = right child)
    while stack:
        obs, parent, side = stack.pop()
        m = obs.shape[0]
        if m == 0:
            continue
        node = len(node_vertex)
        if parent >= 0:
            (node_left if side == 0 else node_right)[parent] = node
        a = P[obs]
        b = P[N[obs]]
        # lo[i, j] = leftOf(edge i start, edge i end, edge j start/end)
        lo1 = _left_of(a[:, None], b[:, None], a[None, :])
        lo2 = _left_of(a[:, None], b[:, None], b[None, :])
        is_left = (lo1 >= -_RVO_EPSILON) & (lo2 >= -_RVO_EPSILON)
        is_right = ~is_left & (lo1 <= _RVO_EPSILON) & (lo2 <= _RVO_EPSILON)
        straddle = ~is_left & ~is_right
        off_diag = ~np.eye(m, dtype=bool)
        n_left = ((is_left | straddle) & off_diag).sum(1)
        n_right = ((is_right | straddle) & off_diag).sum(1)
        # RVO2 keeps the first edge minimising (max(left, right), min(left, right)).
        key = np.maximum(n_left, n_right) * (m + 1) + np.minimum(n_left, n_right)
        i = int(np.argmin(key))
        node_vertex.append(int(obs[i]))
        node_left.append(-1)
        node_right.append(-1)
        i1, i2 = P[obs[i]], P[N[obs[i]]]
        left, right = [], []
        for j in range(m):
            if j == i:
                continue
            oj = int(obs[j])
            if is_left[i, j]:
                left.append(oj)
            elif is_right[i, j]:
                right.append(oj)
            else:
                j1, j2i = P[oj], int(N[oj])
                j2 = P[j2i]
                e = i2 - i1
                t = (e[0] * (j1[1] - i1[1]) - e[1] * (j1[0] - i1[0])) / (
                    e[0] * (j1[1] - j2[1]) - e[1] * (j1[0] - j2[0])
                )
                if n >= cap:
                    cap *= 2
                    P, U, N, R, C = (np.resize(x, (cap,) + x.shape[1:]) for x in (P, U, N, R, C))
                new = n
                n += 1
                P[new] = j1 + t * (j2 - j1)
                U[new] = U[oj]
                R[new] = oj
                N[new] = j2i
                C[new] = True
                N[oj] = new
                R[j2i] = new
                if lo1[i, j] > 0.0:
                    left.append(oj)
                    right.append(new)
                else:
                    right.append(oj)
                    left.append(new)
        stack.append((np.array(right, np.int64), node, 1))
        stack.append((np.array(left, np.int64), node, 0))
    tree = (np.array(node_vertex, np.int64), np.array(node_left, np.int64), np.array(node_right, np.int64))
    P, N = P[:n].copy(), N[:n].copy()
    a, b = P[tree[0]], P[N[tree[0]]]
    e = b - a
    node_edge = np.concatenate([a, b, (e[:, 0] * e[:, 0] + e[:, 1] * e[:, 1])[:, None]], axis=1)
    return (P, U[:n].copy(), N, R[:n].copy(), C[:n].copy()) + tree + (_subtree_boxes(P, N, *tree), node_edge)


def _subtree_boxes(point, next_, node_vertex, node_left, node_right):
    """Bounding box of every subtree's edges. Nodes are in pre-order, so children follow parents.

    The ORCA kernel skips a subtree whose box is out of an agent's range: it holds
    no neighbour, so the neighbours found, and their order, are RVO2's.
    """
    a = point[node_vertex]
    b = point[next_[node_vertex]]
    box = np.concatenate([np.minimum(a, b), np.maximum(a, b)], axis=1)
    for node in range(len(node_vertex) - 1, -1, -1):
        for child in (node_left[node], node_right[node]):
            if child >= 0:
                box[node, :2] = np.minimum(box[node, :2], box[child, :2])
                box[node, 2:] = np.maximum(box[node, 2:], box[child, 2:])
    return box


@dataclass(frozen=True, eq=False)
class ObstaclePack:
    """Several :class:`ObstacleSet` concatenated for one batched numba call.

    Vertex and node indices are global (offset per set); ``set_*`` arrays have one
    entry per set.
    """

    sets: tuple[ObstacleSet, ...]
    point: np.ndarray  # (V, 2)
    unit_dir: np.ndarray  # (V, 2)
    next: np.ndarray  # (V,) global vertex index
    prev: np.ndarray  # (V,)
    convex: np.ndarray  # (V,) bool
    node_vertex: np.ndarray  # (T,) global vertex index
    node_left: np.ndarray  # (T,) global node index, -1 = none
    node_right: np.ndarray  # (T,)
    node_box: np.ndarray  # (T, 4)
    node_edge: np.ndarray  # (T, 5)
    set_vert_start: np.ndarray  # (S + 1,) int64
    set_root: np.ndarray  # (S,) global root node of each set, -1 = no obstacles
    max_vertices: int  # most vertices in one set (sizes the per-agent scratch buffers)

    @classmethod
    def from_sets(cls, sets: Sequence[ObstacleSet]) -> ObstaclePack:
        sets = tuple(sets)
        nv = np.array([s.n_vertices for s in sets], np.int64)
        vstart = np.concatenate([[0], np.cumsum(nv)]).astype(np.int64)
        nt = np.array([s.node_vertex.shape[0] for s in sets], np.int64)
        tstart = np.concatenate([[0], np.cumsum(nt)]).astype(np.int64)

        def cat(parts, dtype, width=None):
            if not parts:
                return np.zeros((0, width) if width else (0,), dtype)
            return np.ascontiguousarray(np.concatenate(parts), dtype)

        def shift(x, off):
            return np.where(x >= 0, x + off, -1)

        z = list(zip(sets, vstart, tstart))
        return cls(
            sets=sets,
            point=cat([s.point for s in sets], np.float64, 2),
            unit_dir=cat([s.unit_dir for s in sets], np.float64, 2),
            next=cat([s.next + v0 for s, v0, _ in z], np.int64),
            prev=cat([s.prev + v0 for s, v0, _ in z], np.int64),
            convex=cat([s.convex for s in sets], np.bool_),
            node_vertex=cat([s.node_vertex + v0 for s, v0, _ in z], np.int64),
            node_left=cat([shift(s.node_left, t0) for s, _, t0 in z], np.int64),
            node_right=cat([shift(s.node_right, t0) for s, _, t0 in z], np.int64),
            node_box=cat([s.node_box for s in sets], np.float64, 4),
            node_edge=cat([s.node_edge for s in sets], np.float64, 5),
            set_vert_start=vstart,
            set_root=np.where(nt > 0, tstart[:-1], -1).astype(np.int64),
            max_vertices=int(nv.max()) if len(nv) else 0,
        )


EMPTY_PACK = ObstaclePack.from_sets([ObstacleSet.from_polygons([])])


def obstacles_from_grid(
    free_mask: np.ndarray,
    origin,
    cell: float,
    simplify: float | None = None,
    min_area_m2: float | None = None,
) -> list[np.ndarray]:
    """Simplified RVO2 obstacle polygons tracing the boundary of a free-space mask.

    ``free_mask`` ``(ny, nx)`` bool (True = free floor), indexed ``[iy, ix]`` with
    cell ``(iy, ix)`` centred at ``origin + ((ix + 0.5) * cell, (iy + 0.5) * cell)``;
    off-grid counts as solid. The free cells are merged into exact polygons
    (cell edges), simplified by a topology-preserving Douglas-Peucker of
    tolerance ``simplify`` metres (default one cell, which removes the staircase
    of slanted walls but keeps box corners) and returned in RVO2's convention:
    each free region's outer boundary clockwise, each solid obstacle inside it
    counter-clockwise. Regions and obstacles smaller than ``min_area_m2``
    (default two cells) are dropped.
    """
    import shapely
    from shapely.geometry.polygon import orient

    free = np.asarray(free_mask, dtype=bool)
    if free.ndim != 2:
        raise FalconInputError(f"free mask must be 2-D (ny, nx), got shape {free.shape}", field="free_mask")
    if not cell > 0:
        raise FalconInputError(f"cell must be > 0 metres, got {cell}", field="cell")
    origin = np.asarray(origin, dtype=np.float64).reshape(2)
    tol = float(cell if simplify is None else simplify)
    min_area = 2.0 * cell * cell if min_area_m2 is None else float(min_area_m2)
    # Runs of free cells along each row, as boxes; their union is the free floor.
    padded = np.pad(free, ((0, 0), (1, 1)), constant_values=False).astype(np.int8)
    step = np.diff(padded, axis=1)
    rows, starts = np.nonzero(step == 1)
    _, ends = np.nonzero(step == -1)  # same row-major order as starts
    if len(rows) == 0:
        return []
    x = origin[0] + np.arange(free.shape[1] + 1) * cell
    y = origin[1] + np.arange(free.shape[0] + 1) * cell
    region = shapely.union_all(shapely.box(x[starts], y[rows], x[ends], y[rows + 1]))
    # Drop collinear points first so that every ring starts on a corner, which
    # Douglas-Peucker keeps (it fixes a ring's first point).
    region = region.simplify(0.0).simplify(tol, preserve_topology=True)
    polygons = []
    for poly in getattr(region, "geoms", [region]):
        if poly.geom_type != "Polygon" or poly.area < min_area:
            continue
        poly = orient(poly, sign=-1.0)  # exterior clockwise, holes counter-clockwise
        for ring in [poly.exterior, *poly.interiors]:
            pts = np.asarray(ring.coords)[:-1]
            if len(pts) >= 3 and abs(_signed_area(pts)) >= min_area:
                polygons.append(pts)
    return polygons


def obstacles_for_navgrid(navgrid, island: int | None = None, **kwargs) -> list[np.ndarray]:
    """Obstacle polygons around the free floor that agents on ``navgrid`` can reach.

    Free pockets holding no navigable cell (of ``island``, or of any island when
    ``None``) are treated as solid, so their boundaries, which agents could only
    see from behind a wall, add no ORCA lines. ``kwargs`` go to :func:`obstacles_from_grid`.
    """
    from scipy import ndimage

    reach = navgrid.navigable if island is None else navgrid.islands == int(island)
    labels, _ = ndimage.label(navgrid.free, structure=np.ones((3, 3), bool))
    keep = np.unique(labels[reach & navgrid.free])
    keep = keep[keep > 0]
    return obstacles_from_grid(np.isin(labels, keep), navgrid.origin, navgrid.cell, **kwargs)


def _signed_area(xy: np.ndarray) -> float:
    """Shoelace area, > 0 for a counter-clockwise loop."""
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))

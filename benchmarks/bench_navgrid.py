"""Navigation grid of a ~300 m² procedural office at 0.05 m: occupancy build and geodesic field.

Targets (issue 2): occupancy grid <= 1.0 s, geodesic field <= 0.1 s. Baselines
measured in the same run: the same down/up vertical ray tests brute-forced in
numpy without a BVH (for the grid), and exact 8-connected Dijkstra
(``scipy.sparse.csgraph``) for the field, whose error against the straight-line
distance in an empty room is reported beside fast marching's.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.sparse import csgraph

from benchmarks.common import median_seconds, table
from falcon.sim.navigation.navgrid import NavGrid, build_navgrid
from falcon.sim.navigation.occupancy import detect_floor_z, grid_frame
from falcon.sim.scenes.procedural import generate_layout, generate_scene

CELL = 0.05  # m
TARGET_AREA = 300.0  # m²


def office_near(area_m2: float) -> int:
    """Seed of the office whose footprint is closest to ``area_m2``."""
    return min(range(40), key=lambda s: abs(generate_layout("office", s).plan.area_m2 - area_m2))


def brute_force_rays(mesh, cell: float, robot_height: float = 1.5, min_obstacle_height: float = 0.1,
                     rows: slice | None = None) -> np.ndarray:
    """Down/up vertical ray tests of :mod:`falcon.sim.navigation.occupancy`, every ray against every triangle."""
    floor_z = detect_floor_z(mesh)
    origin, (ny, nx) = grid_frame(mesh.bounds[:, :2], cell)
    top = floor_z + robot_height
    ys = origin[1] + (np.arange(ny)[rows or slice(None)] + 0.5) * cell
    xs = origin[0] + (np.arange(nx) + 0.5) * cell
    gx, gy = np.meshgrid(xs, ys)
    p = np.column_stack([gx.ravel(), gy.ravel()])
    tri = mesh.triangles
    n = mesh.face_normals
    keep = np.abs(n[:, 2]) > 1e-6  # vertical rays never hit vertical faces
    tri, nz = tri[keep], n[keep, 2]
    a, b, c = tri[:, 0, :2], tri[:, 1, :2], tri[:, 2, :2]
    free = np.zeros(len(p), dtype=bool)
    for s in range(0, len(p), 2048):
        q = p[s:s + 2048, None, :]
        e0 = np.cross(b - a, q - a)
        e1 = np.cross(c - b, q - b)
        e2 = np.cross(a - c, q - c)
        inside = ((e0 >= 0) & (e1 >= 0) & (e2 >= 0)) | ((e0 <= 0) & (e1 <= 0) & (e2 <= 0))
        nn = n[keep]
        z = tri[:, 0, 2] - (nn[:, 0] * (q[..., 0] - tri[:, 0, 0]) + nn[:, 1] * (q[..., 1] - tri[:, 0, 1])) / nz
        down = np.where(inside & (z <= top), z, -np.inf)
        up = np.where(inside & (z >= top), z, np.inf)
        i_down, i_up = down.argmax(axis=1), up.argmin(axis=1)
        hit_z = down.max(axis=1)
        floor_ok = np.isfinite(hit_z) & (nz[i_down] > 0) & (np.abs(hit_z - floor_z) <= min_obstacle_height)
        inside_volume = np.isfinite(up.min(axis=1)) & (nz[i_up] > 0)
        free[s:s + 2048] = floor_ok & ~inside_volume
    return free.reshape(len(ys), nx)


def dijkstra_field(grid: NavGrid, goal_xy) -> np.ndarray:
    """Exact 8-connected Dijkstra distance field (the baseline), ``inf`` where unreachable."""
    ny, nx = grid.shape
    idx = np.arange(ny * nx).reshape(ny, nx)
    nav = grid.navigable
    rows, cols, weights = [], [], []
    for dy, dx, w in ((0, 1, 1.0), (1, 0, 1.0), (1, 1, np.sqrt(2)), (1, -1, np.sqrt(2))):
        # Edges (y, x) -> (y + dy, x + dx) with both ends on the grid and navigable.
        x0, x1 = max(0, -dx), nx - max(0, dx)
        src = (slice(0, ny - dy), slice(x0, x1))
        dst = (slice(dy, ny), slice(x0 + dx, x1 + dx))
        ok = nav[src] & nav[dst]
        a, b = idx[src][ok], idx[dst][ok]
        rows += [a, b]
        cols += [b, a]
        weights += [np.full(len(a), w * grid.cell)] * 2
    graph = sparse.csr_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(ny * nx,) * 2)
    goal = grid.world_to_cell(goal_xy)
    dist = csgraph.dijkstra(graph, indices=int(goal[0] * nx + goal[1]))
    return dist.reshape(ny, nx)


def empty_room_errors() -> tuple[float, float]:
    """Max relative error against the straight-line distance in an empty 20 x 15 m room."""
    grid = NavGrid.from_free_mask(np.ones((300, 400), bool), origin=(0, 0), cell=CELL, robot_radius=0.25)
    goal = np.array([1.0, 1.0])
    iy, ix = np.meshgrid(np.arange(300), np.arange(400), indexing="ij")
    euclid = np.linalg.norm(grid.cell_to_world(np.stack([iy, ix], -1)) - grid.cell_to_world(grid.world_to_cell(goal)), axis=-1)
    far = grid.navigable & (euclid > 2.0)
    out = []
    for field in (grid.geodesic_field(grid.cell_to_world(grid.world_to_cell(goal))), dijkstra_field(grid, goal)):
        out.append(float(np.max(np.abs(field[far] - euclid[far]) / euclid[far])))
    return out[0], out[1]


def run(quick: bool) -> str:
    repeats = 3 if quick else 7
    seed = office_near(TARGET_AREA)
    scene = generate_scene("office", seed)
    mesh = scene.mesh
    grid = build_navgrid(mesh, cell=CELL)
    t_build = median_seconds(lambda: build_navgrid(mesh, cell=CELL), repeats=repeats)

    # Baseline on a band of rows (all rows when not quick), scaled to the full grid.
    ny = grid.shape[0]
    rows = slice(0, ny // 4) if quick else slice(0, ny)
    t_brute = median_seconds(lambda: brute_force_rays(mesh, CELL, rows=rows), repeats=1 if quick else 3, warmup=0)
    t_brute *= ny / (rows.stop - rows.start)
    brute = brute_force_rays(mesh, CELL, rows=slice(0, ny // 4))
    # The rays alone miss the thin-wall slices, so compare only where both say free.
    agree = float(np.mean(brute[grid.free[: ny // 4]]))

    rng = np.random.default_rng(0)
    goals = grid.sample_navigable(rng, repeats + 1)
    it = iter(goals)
    t_fmm = median_seconds(lambda: grid.geodesic_field(next(it)), repeats=repeats)
    t_dijkstra = median_seconds(lambda: dijkstra_field(grid, goals[0]), repeats=max(1, repeats // 2))
    start, goal = grid.sample_navigable(rng, 2)
    t_path = median_seconds(lambda: grid.shortest_path(start, goal), repeats=repeats)
    err_fmm, err_dijkstra = empty_room_errors()

    rows_out = [
        ["occupancy grid + erosion + islands (ours: embree rays + slices)", f"{t_build:.3f}", "<= 1.0", "yes" if t_build <= 1.0 else "NO"],
        ["baseline: same ray tests brute-forced in numpy (no BVH)", f"{t_brute:.3f}", "", ""],
        ["geodesic field, fast marching (ours)", f"{t_fmm:.4f}", "<= 0.1", "yes" if t_fmm <= 0.1 else "NO"],
        ["baseline: 8-connected Dijkstra field (scipy csgraph, incl. graph)", f"{t_dijkstra:.4f}", "", ""],
        ["shortest path (MCP + string pulling)", f"{t_path:.4f}", "", ""],
    ]
    return "\n".join([
        "## Navigation grid (occupancy + geodesics)",
        "",
        f"Procedural office seed {seed}: {scene.meta['area_m2']:.0f} m² footprint, {len(mesh.faces)} triangles, "
        f"grid {grid.shape[1]} x {grid.shape[0]} cells of {CELL} m, free {grid.free_area_m2:.0f} m², "
        f"navigable {grid.navigable_area_m2:.0f} m². Medians of {repeats} runs"
        + (" (quick: the brute-force baseline timed on a quarter of the rows and scaled)." if quick else "."),
        "",
        table(["step", "median s", "target s", "met"], rows_out),
        "",
        f"Speed-up over the baselines: occupancy x{t_brute / t_build:.0f}, geodesic field x{t_dijkstra / t_fmm:.1f}. "
        f"Brute-force rays agree on {100 * agree:.1f} % of our free cells. "
        f"Max relative error against straight-line distance (empty 20 x 15 m room, beyond 2 m): "
        f"fast marching {100 * err_fmm:.2f} %, 8-connected Dijkstra {100 * err_dijkstra:.2f} %.",
    ])


if __name__ == "__main__":
    print(run(quick=True))

"""ORCA (optimal reciprocal collision avoidance), batched, as in the RVO2 library.

One step of van den Berg, Guy, Snape, Lin, Manocha (2011) for every agent of
every batch element: the half-planes ("ORCA lines") from static obstacles
(horizon ``time_horizon_obst``, RVO2's convex/non-convex vertex handling,
already-covered edges, legs and foreign legs) and from the ``max_neighbors``
nearest agents within ``neighbor_dist`` (horizon ``time_horizon``; an
overlapping pair uses the cut-off circle of one ``time_step``), then the 2D
linear program against the max-speed disc with the 3D fallback (obstacle lines
stay hard). RVO2's update order holds: :func:`orca_step` computes every new
velocity from the previous state; :func:`advance_positions` then applies
``p += v * dt``.

Computation is float64 (RVO2 is float32); given the same state the results agree
with RVO2 to float32 precision. The kernels are numba, parallel over batch
elements, with per-batch obstacle sets (:class:`~falcon.envs.obstacles.ObstaclePack`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numba as nb
import numpy as np

from falcon.envs.obstacles import EMPTY_PACK, ObstaclePack, ObstacleSet
from falcon.envs.orca_lp import RVO_EPSILON, det, linear_program2, linear_program3
from falcon.errors import FalconInputError


@dataclass(frozen=True)
class OrcaParams:
    """RVO2's agent parameters shared by all agents (radius and max speed are per agent)."""

    neighbor_dist: float = 5.0  # m, agents farther than this are ignored
    max_neighbors: int = 10  # nearest agents considered per agent
    time_horizon: float = 2.0  # s, horizon of the agent-agent velocity obstacles
    time_horizon_obst: float = 1.0  # s, horizon of the agent-obstacle velocity obstacles
    time_step: float = 0.25  # s, simulation step (the collision case uses 1 / time_step)

    def __post_init__(self):
        for name in ("neighbor_dist", "time_horizon", "time_horizon_obst", "time_step"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0 and math.isfinite(value)):
                raise FalconInputError(f"must be a finite number > 0, got {value!r}", field=f"orca.{name}")
        if not (isinstance(self.max_neighbors, (int, np.integer)) and self.max_neighbors >= 0):
            raise FalconInputError(f"must be an integer >= 0, got {self.max_neighbors!r}", field="orca.max_neighbors")


@nb.njit(cache=True)
def _obstacle_lines(px, py, vx, vy, r, max_speed, tho, set_id, P, U, NXT, PRV, CVX,
                    node_vertex, node_left, node_right, set_root, lines, cand_d, cand_e, stack):
    """Append the obstacle ORCA lines of one agent to ``lines``; returns their count."""
    if set_id < 0 or set_root[set_id] < 0:
        return 0
    rng = tho * max_speed + r
    range_sq = rng * rng
    # RVO2's queryObstacleTreeRecursive, with an explicit stack: (node, 0) descends
    # to the agent's side first, (node, 1) then tries the node's edge and the far side.
    n_nb = 0
    top = 0
    stack[0, 0] = set_root[set_id]
    stack[0, 1] = 0
    top = 1
    while top > 0:
        top -= 1
        node = stack[top, 0]
        stage = stack[top, 1]
        e = node_vertex[node]
        ax = P[e, 0]
        ay = P[e, 1]
        bx = P[NXT[e], 0]
        by = P[NXT[e], 1]
        left_of = det(ax - px, ay - py, bx - ax, by - ay)
        if stage == 0:
            stack[top, 1] = 1
            top += 1
            near = node_left[node] if left_of >= 0.0 else node_right[node]
            if near >= 0:
                stack[top, 0] = near
                stack[top, 1] = 0
                top += 1
            continue
        ex = bx - ax
        ey = by - ay
        if left_of * left_of / (ex * ex + ey * ey) >= range_sq:
            continue
        if left_of < 0.0:
            # The agent is on the edge's right (outside): RVO2's insertObstacleNeighbor.
            s = ((px - ax) * ex + (py - ay) * ey) / (ex * ex + ey * ey)
            if s < 0.0:
                d = (px - ax) ** 2 + (py - ay) ** 2
            elif s > 1.0:
                d = (px - bx) ** 2 + (py - by) ** 2
            else:
                d = (px - ax - s * ex) ** 2 + (py - ay - s * ey) ** 2
            if d < range_sq:
                k = n_nb
                while k > 0 and d < cand_d[k - 1]:
                    cand_d[k] = cand_d[k - 1]
                    cand_e[k] = cand_e[k - 1]
                    k -= 1
                cand_d[k] = d
                cand_e[k] = e
                n_nb += 1
        far = node_right[node] if left_of >= 0.0 else node_left[node]
        if far >= 0:
            stack[top, 0] = far
            stack[top, 1] = 0
            top += 1

    inv_t = 1.0 / tho
    r_sq = r * r
    n = 0
    for q in range(n_nb):
        o1 = cand_e[q]
        o2 = NXT[o1]
        r1x = P[o1, 0] - px
        r1y = P[o1, 1] - py
        r2x = P[o2, 0] - px
        r2y = P[o2, 1] - py
        covered = False
        for j in range(n):
            if (det(inv_t * r1x - lines[j, 0], inv_t * r1y - lines[j, 1], lines[j, 2], lines[j, 3]) - inv_t * r
                    >= -RVO_EPSILON
                    and det(inv_t * r2x - lines[j, 0], inv_t * r2y - lines[j, 1], lines[j, 2], lines[j, 3])
                    - inv_t * r >= -RVO_EPSILON):
                covered = True
                break
        if covered:
            continue
        dist_sq1 = r1x * r1x + r1y * r1y
        dist_sq2 = r2x * r2x + r2y * r2y
        ovx = P[o2, 0] - P[o1, 0]
        ovy = P[o2, 1] - P[o1, 1]
        s = (-r1x * ovx - r1y * ovy) / (ovx * ovx + ovy * ovy)
        dist_sq_line = (-r1x - s * ovx) ** 2 + (-r1y - s * ovy) ** 2
        if s < 0.0 and dist_sq1 <= r_sq:
            # Collision with the left vertex; ignored if non-convex.
            if CVX[o1]:
                norm = math.sqrt(dist_sq1)
                lines[n, 0] = 0.0
                lines[n, 1] = 0.0
                lines[n, 2] = -r1y / norm
                lines[n, 3] = r1x / norm
                n += 1
            continue
        if s > 1.0 and dist_sq2 <= r_sq:
            # Collision with the right vertex; ignored if non-convex or left to the next edge.
            if CVX[o2] and det(r2x, r2y, U[o2, 0], U[o2, 1]) >= 0.0:
                norm = math.sqrt(dist_sq2)
                lines[n, 0] = 0.0
                lines[n, 1] = 0.0
                lines[n, 2] = -r2y / norm
                lines[n, 3] = r2x / norm
                n += 1
            continue
        if 0.0 <= s <= 1.0 and dist_sq_line <= r_sq:
            # Collision with the edge itself.
            lines[n, 0] = 0.0
            lines[n, 1] = 0.0
            lines[n, 2] = -U[o1, 0]
            lines[n, 3] = -U[o1, 1]
            n += 1
            continue
        # No collision: legs. Seen obliquely, both legs come from one vertex;
        # at a non-convex vertex the leg extends the cut-off line.
        if s < 0.0 and dist_sq_line <= r_sq:
            if not CVX[o1]:
                continue
            o2 = o1
            leg1 = math.sqrt(dist_sq1 - r_sq)
            llx = (r1x * leg1 - r1y * r) / dist_sq1
            lly = (r1x * r + r1y * leg1) / dist_sq1
            rlx = (r1x * leg1 + r1y * r) / dist_sq1
            rly = (-r1x * r + r1y * leg1) / dist_sq1
        elif s > 1.0 and dist_sq_line <= r_sq:
            if not CVX[o2]:
                continue
            o1 = o2
            leg2 = math.sqrt(dist_sq2 - r_sq)
            llx = (r2x * leg2 - r2y * r) / dist_sq2
            lly = (r2x * r + r2y * leg2) / dist_sq2
            rlx = (r2x * leg2 + r2y * r) / dist_sq2
            rly = (-r2x * r + r2y * leg2) / dist_sq2
        else:
            if CVX[o1]:
                leg1 = math.sqrt(dist_sq1 - r_sq)
                llx = (r1x * leg1 - r1y * r) / dist_sq1
                lly = (r1x * r + r1y * leg1) / dist_sq1
            else:
                llx = -U[o1, 0]
                lly = -U[o1, 1]
            if CVX[o2]:
                leg2 = math.sqrt(dist_sq2 - r_sq)
                rlx = (r2x * leg2 + r2y * r) / dist_sq2
                rly = (-r2x * r + r2y * leg2) / dist_sq2
            else:
                rlx = U[o1, 0]
                rly = U[o1, 1]
        # A leg pointing into the neighbouring edge is replaced by that edge ("foreign" leg).
        left_nb = PRV[o1]
        left_foreign = False
        right_foreign = False
        if CVX[o1] and det(llx, lly, -U[left_nb, 0], -U[left_nb, 1]) >= 0.0:
            llx = -U[left_nb, 0]
            lly = -U[left_nb, 1]
            left_foreign = True
        if CVX[o2] and det(rlx, rly, U[o2, 0], U[o2, 1]) <= 0.0:
            rlx = U[o2, 0]
            rly = U[o2, 1]
            right_foreign = True
        lcx = inv_t * (P[o1, 0] - px)
        lcy = inv_t * (P[o1, 1] - py)
        rcx = inv_t * (P[o2, 0] - px)
        rcy = inv_t * (P[o2, 1] - py)
        cvx_ = rcx - lcx
        cvy_ = rcy - lcy
        same = o1 == o2
        t = 0.5 if same else ((vx - lcx) * cvx_ + (vy - lcy) * cvy_) / (cvx_ * cvx_ + cvy_ * cvy_)
        t_left = (vx - lcx) * llx + (vy - lcy) * lly
        t_right = (vx - rcx) * rlx + (vy - rcy) * rly
        if (t < 0.0 and t_left < 0.0) or (same and t_left < 0.0 and t_right < 0.0):
            # Project on the left cut-off circle.
            wx = vx - lcx
            wy = vy - lcy
            wl = math.sqrt(wx * wx + wy * wy)
            wx /= wl
            wy /= wl
            lines[n, 0] = lcx + r * inv_t * wx
            lines[n, 1] = lcy + r * inv_t * wy
            lines[n, 2] = wy
            lines[n, 3] = -wx
            n += 1
            continue
        if t > 1.0 and t_right < 0.0:
            # Project on the right cut-off circle.
            wx = vx - rcx
            wy = vy - rcy
            wl = math.sqrt(wx * wx + wy * wy)
            wx /= wl
            wy /= wl
            lines[n, 0] = rcx + r * inv_t * wx
            lines[n, 1] = rcy + r * inv_t * wy
            lines[n, 2] = wy
            lines[n, 3] = -wx
            n += 1
            continue
        # Project on the left leg, right leg or cut-off line, whichever is closest.
        d_cut = math.inf if (t < 0.0 or t > 1.0 or same) else (vx - lcx - t * cvx_) ** 2 + (vy - lcy - t * cvy_) ** 2
        d_left = math.inf if t_left < 0.0 else (vx - lcx - t_left * llx) ** 2 + (vy - lcy - t_left * lly) ** 2
        d_right = math.inf if t_right < 0.0 else (vx - rcx - t_right * rlx) ** 2 + (vy - rcy - t_right * rly) ** 2
        if d_cut <= d_left and d_cut <= d_right:
            dx = -U[o1, 0]
            dy = -U[o1, 1]
            ox = lcx
            oy = lcy
        elif d_left <= d_right:
            if left_foreign:
                continue
            dx = llx
            dy = lly
            ox = lcx
            oy = lcy
        else:
            if right_foreign:
                continue
            dx = -rlx
            dy = -rly
            ox = rcx
            oy = rcy
        lines[n, 0] = ox + r * inv_t * (-dy)
        lines[n, 1] = oy + r * inv_t * dx
        lines[n, 2] = dx
        lines[n, 3] = dy
        n += 1
    return n


@nb.njit(cache=True)
def _agent_lines(i, pos, vel, radius, active, n_agents, neighbor_dist, max_neighbors, th, dt,
                 lines, n, nb_d, nb_j):
    """Append the agent ORCA lines of agent ``i`` (rows of one batch element); returns the new count."""
    px = pos[i, 0]
    py = pos[i, 1]
    range_sq = neighbor_dist * neighbor_dist
    n_nb = 0
    if max_neighbors > 0:
        for j in range(n_agents):
            if j == i or not active[j]:
                continue
            d = (px - pos[j, 0]) ** 2 + (py - pos[j, 1]) ** 2
            if d < range_sq:
                if n_nb < max_neighbors:
                    n_nb += 1
                k = n_nb - 1
                while k > 0 and d < nb_d[k - 1]:
                    nb_d[k] = nb_d[k - 1]
                    nb_j[k] = nb_j[k - 1]
                    k -= 1
                nb_d[k] = d
                nb_j[k] = j
                if n_nb == max_neighbors:
                    range_sq = nb_d[n_nb - 1]
    inv_th = 1.0 / th
    for q in range(n_nb):
        j = nb_j[q]
        rpx = pos[j, 0] - px
        rpy = pos[j, 1] - py
        rvx = vel[i, 0] - vel[j, 0]
        rvy = vel[i, 1] - vel[j, 1]
        dist_sq = rpx * rpx + rpy * rpy
        cr = radius[i] + radius[j]
        cr_sq = cr * cr
        if dist_sq > cr_sq:
            wx = rvx - inv_th * rpx
            wy = rvy - inv_th * rpy
            wl_sq = wx * wx + wy * wy
            dot1 = wx * rpx + wy * rpy
            if dot1 < 0.0 and dot1 * dot1 > cr_sq * wl_sq:
                # Project on the cut-off circle.
                wl = math.sqrt(wl_sq)
                uwx = wx / wl
                uwy = wy / wl
                dx = uwy
                dy = -uwx
                ux = (cr * inv_th - wl) * uwx
                uy = (cr * inv_th - wl) * uwy
            else:
                # Project on the nearer leg.
                leg = math.sqrt(dist_sq - cr_sq)
                if det(rpx, rpy, wx, wy) > 0.0:
                    dx = (rpx * leg - rpy * cr) / dist_sq
                    dy = (rpx * cr + rpy * leg) / dist_sq
                else:
                    dx = -(rpx * leg + rpy * cr) / dist_sq
                    dy = -(-rpx * cr + rpy * leg) / dist_sq
                dot2 = rvx * dx + rvy * dy
                ux = dot2 * dx - rvx
                uy = dot2 * dy - rvy
        else:
            # Overlapping: the cut-off circle of one time step.
            inv_dt = 1.0 / dt
            wx = rvx - inv_dt * rpx
            wy = rvy - inv_dt * rpy
            wl = math.sqrt(wx * wx + wy * wy)
            uwx = wx / wl
            uwy = wy / wl
            dx = uwy
            dy = -uwx
            ux = (cr * inv_dt - wl) * uwx
            uy = (cr * inv_dt - wl) * uwy
        lines[n, 0] = vel[i, 0] + 0.5 * ux
        lines[n, 1] = vel[i, 1] + 0.5 * uy
        lines[n, 2] = dx
        lines[n, 3] = dy
        n += 1
    return n


@nb.njit(cache=True)
def _orca_env(b, pos, vel, pref, radius, max_speed, active, set_ids, P, U, NXT, PRV, CVX,
              node_vertex, node_left, node_right, set_root, max_verts,
              neighbor_dist, max_neighbors, th, tho, dt, out, feasible):
    """New velocities of every agent of batch element ``b`` (written to ``out[b]``).

    ``feasible[b, i]`` is set False where the 2D program failed and the 3D
    fallback chose the least-bad velocity (ORCA's guarantee does not hold there).
    """
    n_agents = pos.shape[1]
    cap = max_verts + n_agents + 1
    lines = np.empty((cap, 4))
    proj = np.empty((cap, 4))
    cand_d = np.empty(max_verts + 1)
    cand_e = np.empty(max_verts + 1, np.int64)
    stack = np.empty((2 * max_verts + 2, 2), np.int64)
    nb_d = np.empty(n_agents + 1)
    nb_j = np.empty(n_agents + 1, np.int64)
    set_id = set_ids[b]
    for i in range(n_agents):
        feasible[b, i] = True
        if not active[b, i]:
            out[b, i, 0] = 0.0
            out[b, i, 1] = 0.0
            continue
        n_obst = _obstacle_lines(pos[b, i, 0], pos[b, i, 1], vel[b, i, 0], vel[b, i, 1], radius[b, i],
                                 max_speed[b, i], tho, set_id, P, U, NXT, PRV, CVX, node_vertex, node_left, node_right, set_root,
                                 lines, cand_d, cand_e, stack)
        n = _agent_lines(i, pos[b], vel[b], radius[b], active[b], n_agents, neighbor_dist, max_neighbors,
                         th, dt, lines, n_obst, nb_d, nb_j)
        fail, rx, ry = linear_program2(lines, n, max_speed[b, i], pref[b, i, 0], pref[b, i, 1], False, 0.0, 0.0)
        if fail < n:
            feasible[b, i] = False
            rx, ry = linear_program3(lines, n, n_obst, fail, max_speed[b, i], rx, ry, proj)
        out[b, i, 0] = rx
        out[b, i, 1] = ry


def _make_batch(parallel):
    loop = nb.prange if parallel else range

    def orca_batch(pos, vel, pref, radius, max_speed, active, set_ids, P, U, NXT, PRV, CVX, node_vertex,
                   node_left, node_right, set_root, max_verts, neighbor_dist,
                   max_neighbors, th, tho, dt, out, feasible):
        for b in loop(pos.shape[0]):
            _orca_env(b, pos, vel, pref, radius, max_speed, active, set_ids, P, U, NXT, PRV, CVX, node_vertex,
                      node_left, node_right, set_root, max_verts, neighbor_dist,
                      max_neighbors, th, tho, dt, out, feasible)

    return nb.njit(cache=True, parallel=parallel)(orca_batch)


_orca_batch_serial = _make_batch(False)
_orca_batch_parallel = _make_batch(True)


def pack_args(pack: ObstaclePack) -> tuple:
    """The obstacle arrays of ``pack`` in the kernels' argument order."""
    return (pack.point, pack.unit_dir, pack.next, pack.prev, pack.convex, pack.node_vertex, pack.node_left,
            pack.node_right, pack.set_root, pack.max_vertices)


def orca_batch_kernel(parallel: bool = True):
    """The compiled batch kernel (for callers that keep their own arrays, e.g. the crowd)."""
    return _orca_batch_parallel if parallel else _orca_batch_serial


def orca_step(
    pos: np.ndarray,
    vel: np.ndarray,
    pref_vel: np.ndarray,
    radius: np.ndarray | float,
    max_speed: np.ndarray | float,
    active: np.ndarray | None = None,
    obstacles: ObstacleSet | ObstaclePack | Sequence[ObstacleSet] | None = None,
    params: OrcaParams = OrcaParams(),
    obstacle_index: np.ndarray | None = None,
    parallel: bool = True,
    return_feasible: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """One ORCA step: the new velocities of all agents, from the previous state.

    Args:
        pos, vel, pref_vel: ``(..., N, 2)`` positions (m), current velocities and
            preferred velocities (m/s); the leading dims are a batch of
            independent groups (sub-environments).
        radius, max_speed: ``(..., N)`` (or scalars) agent radius (m) and max speed (m/s).
        active: ``(..., N)`` bool; inactive agents get velocity 0 and are no one's neighbour.
        obstacles: ``None``, one :class:`ObstacleSet` for every group, a sequence of
            sets (one per group, or indexed by ``obstacle_index``) or an :class:`ObstaclePack`.
        params: :class:`OrcaParams` (neighbours, horizons, time step).
        obstacle_index: ``(...)`` int, the set of each group (``-1`` = no obstacles).
        parallel: run batch elements on numba's thread pool (else one thread).
        return_feasible: also return ``(..., N)`` bool, False where the 2D linear
            program was infeasible and the 3D fallback was used.

    Returns:
        ``(..., N, 2)`` float64 new velocities (and the feasibility mask); positions
        are not changed (see :func:`advance_positions`).
    """
    pos = np.asarray(pos, dtype=np.float64)
    if pos.ndim < 2 or pos.shape[-1] != 2:
        raise FalconInputError(f"pos must have shape (..., N, 2), got {pos.shape}", field="pos")
    lead, n = pos.shape[:-2], pos.shape[-2]
    g = int(np.prod(lead)) if lead else 1

    def as_vec(x, name):
        x = np.asarray(x, dtype=np.float64)
        if x.shape != pos.shape:
            raise FalconInputError(f"{name} must have shape {pos.shape}, got {x.shape}", field=name)
        return np.ascontiguousarray(x.reshape(g, n, 2))

    def as_scalar(x, name, dtype=np.float64):
        x = np.broadcast_to(np.asarray(x, dtype=dtype), lead + (n,)) if np.ndim(x) <= len(lead) + 1 else None
        if x is None:
            raise FalconInputError(f"{name} must broadcast to {lead + (n,)}", field=name)
        return np.ascontiguousarray(x.reshape(g, n))

    vel_ = as_vec(vel, "vel")
    pref_ = as_vec(pref_vel, "pref_vel")
    radius_ = as_scalar(radius, "radius")
    speed_ = as_scalar(max_speed, "max_speed")
    active_ = as_scalar(True if active is None else active, "active", bool)
    pack, set_ids = _resolve_obstacles(obstacles, obstacle_index, lead, g)
    out = np.empty((g, n, 2))
    feasible = np.empty((g, n), bool)
    kernel = orca_batch_kernel(parallel)
    kernel(np.ascontiguousarray(pos.reshape(g, n, 2)), vel_, pref_, radius_, speed_, active_, set_ids,
           *pack_args(pack), float(params.neighbor_dist), int(params.max_neighbors), float(params.time_horizon),
           float(params.time_horizon_obst), float(params.time_step), out, feasible)
    if return_feasible:
        return out.reshape(pos.shape), feasible.reshape(pos.shape[:-1])
    return out.reshape(pos.shape)


def _resolve_obstacles(obstacles, obstacle_index, lead, g):
    """``(pack, per-group set index)`` for :func:`orca_step`'s obstacle argument."""
    if obstacles is None:
        return EMPTY_PACK, np.full(g, -1, np.int64)
    if isinstance(obstacles, ObstacleSet):
        pack = ObstaclePack.from_sets([obstacles])
        default = np.zeros(g, np.int64)
    elif isinstance(obstacles, ObstaclePack):
        pack = obstacles
        default = None
    else:
        pack = ObstaclePack.from_sets(list(obstacles))
        default = np.arange(g, dtype=np.int64) if len(pack.sets) == g else None
    if obstacle_index is None:
        if default is None:
            raise FalconInputError(
                f"obstacle_index is required: {len(pack.sets)} obstacle sets for {g} groups", field="obstacle_index"
            )
        return pack, default
    idx = np.asarray(obstacle_index, dtype=np.int64).reshape(-1)
    if idx.shape[0] != g or (idx >= len(pack.sets)).any() or (idx < -1).any():
        raise FalconInputError(
            f"obstacle_index must have shape {lead} with values in -1..{len(pack.sets) - 1}", field="obstacle_index"
        )
    return pack, idx


def advance_positions(pos: np.ndarray, vel: np.ndarray, dt: float, active: np.ndarray | None = None) -> np.ndarray:
    """RVO2's position update ``p + v * dt``; inactive agents stay where they are."""
    pos = np.asarray(pos, dtype=np.float64)
    moved = pos + np.asarray(vel, dtype=np.float64) * dt
    if active is None:
        return moved
    return np.where(np.asarray(active, bool)[..., None], moved, pos)

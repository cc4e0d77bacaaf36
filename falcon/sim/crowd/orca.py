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
with RVO2 to float32 precision (except where an agent touches a wall or another
agent to within float32 resolution, where the two take different, equally valid
branches). The kernels are numba, optionally threaded over batch elements, with
per-batch obstacle sets (:class:`~falcon.sim.crowd.obstacles.ObstaclePack`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numba as nb
import numpy as np

from falcon.sim.crowd.obstacles import EMPTY_PACK, ObstaclePack, ObstacleSet
from falcon.sim.crowd.orca_lines import agent_lines, obstacle_lines
from falcon.sim.crowd.orca_lp import linear_program2, linear_program3
from falcon.sim.crowd.orca_neighbors import NEIGHBOR_SEARCHES, build_grid, grid_min_agents, neighbor_scratch
from falcon.errors import FalconInputError


@dataclass(frozen=True)
class OrcaParams:
    """RVO2's agent parameters shared by all agents (radius and max speed are per agent)."""

    neighbor_dist: float = 5.0  # m, agents farther than this are ignored
    max_neighbors: int = 10  # nearest agents considered per agent
    time_horizon: float = 2.0  # s, horizon of the agent-agent velocity obstacles
    # s, horizon of the agent-obstacle velocity obstacles; >= time_step keeps walls uncrossable. Short, because
    # an agent heading at a wall d metres away may approach it at only (d - radius) / time_horizon_obst.
    time_horizon_obst: float = 0.5
    time_step: float = 0.25  # s, simulation step (the collision case uses 1 / time_step)
    # How agent neighbours are found (same neighbours either way): "grid" (a uniform grid built per step),
    # "scan" (every agent), "auto" (the grid from the measured crossover; see falcon.sim.crowd.orca_neighbors).
    neighbor_search: str = "auto"

    def __post_init__(self):
        for name in ("neighbor_dist", "time_horizon", "time_horizon_obst", "time_step"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0 and math.isfinite(value)):
                raise FalconInputError(f"must be a finite number > 0, got {value!r}", field=f"orca.{name}")
        if not (isinstance(self.max_neighbors, (int, np.integer)) and self.max_neighbors >= 0):
            raise FalconInputError(f"must be an integer >= 0, got {self.max_neighbors!r}", field="orca.max_neighbors")
        if self.neighbor_search not in NEIGHBOR_SEARCHES:
            raise FalconInputError(f"must be one of {', '.join(NEIGHBOR_SEARCHES)}, got {self.neighbor_search!r}",
                                   field="orca.neighbor_search")


@nb.njit(cache=True, inline="always")
def _orca_env(b, pos, vel, pref, radius, max_speed, active, set_ids, obst, params, out, feasible, robot, robot_share,
              with_grid):
    """New velocities of every agent of batch element ``b`` (written to ``out[b]``).

    ``obst`` is :func:`pack_args`, ``params`` :func:`params_args`.
    ``feasible[b, i]`` is set False where the 2D program failed and the 3D
    fallback chose the least-bad velocity (ORCA's guarantee does not hold there).
    Agent ``robot`` (-1: none) is avoided with the share ``robot_share`` (see :func:`agent_lines`).
    ``with_grid`` (:func:`uses_grid`) is a compile-time constant of each kernel: the scan's kernels
    carry no grid code (a run-time switch slowed the 6-human crowd step by ~12 %, measured on this machine).
    """
    neighbor_dist, max_neighbors, th, tho, dt = params
    max_verts = obst[-1]
    n_agents = pos.shape[1]
    cap = max_verts + n_agents + 1
    lines = np.empty((cap, 4))
    proj = np.empty((cap, 4))
    cand_d = np.empty(max_verts + 1)
    cand_e = np.empty(max_verts + 1, np.int64)
    stack = np.empty(2 * max_verts + 2, np.int64)
    use_grid = with_grid and max_neighbors > 0
    nb_d, nb_j = neighbor_scratch(n_agents, use_grid)
    on_grid = use_grid and build_grid(b, pos, active, n_agents, neighbor_dist, nb_d, nb_j)
    set_id = set_ids[b]
    for i in range(n_agents):
        feasible[b, i] = True
        if not active[b, i]:
            out[b, i, 0] = 0.0
            out[b, i, 1] = 0.0
            continue
        n_obst = obstacle_lines(pos[b, i, 0], pos[b, i, 1], vel[b, i, 0], vel[b, i, 1], radius[b, i],
                                max_speed[b, i], tho, set_id, obst, lines, cand_d, cand_e, stack)
        n = agent_lines(b, i, pos, vel, radius, active, n_agents, neighbor_dist, max_neighbors,
                        th, dt, lines, n_obst, nb_d, nb_j, on_grid, robot, robot_share)
        fail, rx, ry = linear_program2(lines, n, max_speed[b, i], pref[b, i, 0], pref[b, i, 1], False, 0.0, 0.0)
        if fail < n:
            feasible[b, i] = False
            rx, ry = linear_program3(lines, n, n_obst, fail, max_speed[b, i], rx, ry, proj)
        out[b, i, 0] = rx
        out[b, i, 1] = ry


@functools.cache
def _make_batch(parallel, with_grid):
    loop = nb.prange if parallel else range

    def orca_batch(pos, vel, pref, radius, max_speed, active, set_ids, obst, params, out, feasible):
        for b in loop(pos.shape[0]):
            _orca_env(b, pos, vel, pref, radius, max_speed, active, set_ids, obst, params, out, feasible, -1, 0.5,
                      with_grid)

    return nb.njit(cache=True, parallel=parallel)(orca_batch)


def pack_args(pack: ObstaclePack) -> tuple:
    """The obstacle arrays of ``pack`` as the kernels take them (one tuple argument)."""
    return (pack.point, pack.unit_dir, pack.next, pack.prev, pack.convex, pack.node_vertex, pack.node_left,
            pack.node_right, pack.node_box, pack.node_edge, pack.set_root, pack.max_vertices)


def params_args(params: OrcaParams, dt: float | None = None) -> tuple:
    """``(neighbor_dist, max_neighbors, time_horizon, time_horizon_obst, dt)`` as the kernels take them."""
    return (float(params.neighbor_dist), int(params.max_neighbors), float(params.time_horizon),
            float(params.time_horizon_obst), float(params.time_step if dt is None else dt))


def uses_grid(params: OrcaParams, n_agents: int) -> bool:
    """Whether batch elements of ``n_agents`` slots find neighbours on the grid (else by the scan)."""
    return params.max_neighbors > 0 and n_agents >= grid_min_agents(params.neighbor_search)


def orca_batch_kernel(parallel: bool = False, with_grid: bool = False):
    """The compiled batch kernel (for callers that keep their own arrays); ``with_grid`` from :func:`uses_grid`.

    Each (parallel, with_grid) pair is its own kernel, compiled (or loaded from numba's cache) on first use.
    """
    return _make_batch(bool(parallel), bool(with_grid))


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
    parallel: bool = False,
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
        parallel: run batch elements on numba's thread pool (default one thread:
            measured faster on this project's 2 shared cores, see BENCHMARKS.md).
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
    kernel = orca_batch_kernel(parallel, uses_grid(params, n))
    kernel(np.ascontiguousarray(pos.reshape(g, n, 2)), vel_, pref_, radius_, speed_, active_, set_ids,
           pack_args(pack), params_args(params), out, feasible)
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

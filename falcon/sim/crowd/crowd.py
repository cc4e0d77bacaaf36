"""The humans of SPEC §3: every human of every sub-environment, stepped with arrays.

Each human walks ``start -> goal 1 -> goal 2`` along shortest paths on the
scene's navigation grid (string-pulled waypoints), at its own speed; it rests at
goal 1 for a random time and stops for good at goal 2. Its preferred velocity
is the displacement that its *plan* (path, speed, rest) would make in one step,
divided by ``dt``; ORCA (:mod:`falcon.sim.crowd.orca`) between the humans of a
sub-environment and the scene's obstacles turns it into the actual velocity.
With ``avoid_robot`` the robot is one more ORCA agent that the humans avoid
(it is not moved by the crowd), each taking ``robot_responsibility`` of the
avoiding (ORCA's reciprocal 0.5 between humans); a *distracted* human (set at
reset) solves its ORCA without the robot among its neighbours.

Futures are time-indexed: the positions at ``t + k dt`` (k = 1..H) that the
plan gives from the current state, including the remaining rest, ignoring
future avoidance. A human that is not pushed off its plan is exactly at its
k = 1 future after the next step.

Absent humans have ``mask`` False; their rows hold zeros, which mean nothing.
"""

from __future__ import annotations

import functools
import logging
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field

import numba as nb
import numpy as np

from falcon.sim.crowd.obstacles import EMPTY_PACK, ObstaclePack, ObstacleSet
from falcon.sim.crowd.orca import OrcaParams, pack_args, params_args, uses_grid
from falcon.sim.crowd.robot_agent import orca_humans
from falcon.errors import FalconInputError

log = logging.getLogger(__name__)

WALK_TO_GOAL1, REST, WALK_TO_GOAL2, DONE = 0, 1, 2, 3
# Metres: a human whose ORCA velocity reproduced its plan is taken to be on it.
_ON_PLAN_TOL = 1e-6


@dataclass(frozen=True)
class CrowdConfig:
    """Human behaviour and avoidance parameters."""

    dt: float = 0.25  # s, default step length (step() and futures() take their own dt)
    human_radius: float = 0.3  # m, disc used by ORCA (and by collision checks downstream)
    rest_range_s: tuple[float, float] = (0.0, 3.0)  # s, rest at goal 1 drawn uniformly per human per episode
    avoid_robot: bool = False  # humans treat the robot as an ORCA agent (it does not reciprocate)
    robot_radius: float = 0.25  # m, the robot's ORCA disc when avoid_robot
    robot_responsibility: float = 0.5  # share of avoiding a human takes on against the robot, in (0, 1] (0.5: ORCA's)
    waypoint_radius: float = 0.2  # m, a waypoint is passed within max(this, one step of walking)
    goal_radius: float = 0.2  # m, a goal counts as reached within this when avoidance kept a human off it
    path_clearance: float = 0.1  # m kept between a human's disc and obstacles when planning paths (>= 0)
    max_speed_factor: float = 1.0  # ORCA max speed = factor x the human's walking speed
    orca: OrcaParams = field(default_factory=OrcaParams)  # neighbours and horizons (time_step = dt of step())
    parallel: bool = False  # numba threads over sub-environments (measured slower on 2 shared cores)
    path_cache_size: int | None = None  # planned legs kept (LRU); None: every leg planned is kept (episodes repeat)

    def __post_init__(self):
        for name in ("dt", "human_radius", "robot_radius", "waypoint_radius", "goal_radius", "max_speed_factor"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0):
                raise FalconInputError(f"must be a number > 0, got {value!r}", field=f"crowd.{name}")
        if not (isinstance(self.path_clearance, (int, float)) and self.path_clearance >= 0):
            raise FalconInputError(f"must be a number >= 0, got {self.path_clearance!r}", field="crowd.path_clearance")
        share = self.robot_responsibility
        if isinstance(share, bool) or not (isinstance(share, (int, float)) and 0 < share <= 1):
            raise FalconInputError(f"must be a number in (0, 1], got {share!r}", field="crowd.robot_responsibility")
        lo_hi = tuple(self.rest_range_s)
        if len(lo_hi) != 2 or not (0 <= lo_hi[0] <= lo_hi[1]):
            raise FalconInputError(f"must be [min, max] seconds with 0 <= min <= max, got {self.rest_range_s!r}",
                                   field="crowd.rest_range_s")
        object.__setattr__(self, "rest_range_s", (float(lo_hi[0]), float(lo_hi[1])))


@nb.njit(cache=True)
def _advance(path, n_pts, g1, px, py, idx, phase, rest_left, speed, tau):
    """Follow the plan for ``tau`` seconds from a state; returns the new state.

    ``path`` (K, 2) waypoints after the start; goal 1 is ``path[g1]``, goal 2
    ``path[n_pts - 1]``; ``idx`` is the next waypoint.
    """
    while tau > 1e-12:
        if phase == REST:
            if rest_left > tau:
                rest_left -= tau
                break
            tau -= rest_left
            rest_left = 0.0
            idx = g1 + 1
            phase = WALK_TO_GOAL2 if idx < n_pts else DONE
            continue
        if phase == DONE or speed <= 0.0:
            break
        goal = g1 if phase == WALK_TO_GOAL1 else n_pts - 1
        tx = path[idx, 0]
        ty = path[idx, 1]
        d = np.hypot(tx - px, ty - py)
        reach = speed * tau
        if reach < d:
            px += (tx - px) / d * reach
            py += (ty - py) / d * reach
            break
        px = tx
        py = ty
        tau -= d / speed
        if idx == goal:
            phase += 1  # goal 1 -> rest, goal 2 -> done
        else:
            idx += 1
    return px, py, idx, phase, rest_left


@nb.njit(cache=True, inline="always")
def _crowd_env(b, m_humans, plan, behaviour, orca_state, scratch, set_ids, obst, params, robot, with_grid, with_robot):
    """One step of sub-environment ``b``: plan -> ORCA -> move -> update schedules.

    ``plan`` = (path, n_pts, g1, speed, wp, phase, rest_left); ``behaviour`` =
    (waypoint_radius, goal_radius, on_plan_tol); ``orca_state`` = (pos, vel, pref,
    radius, max_speed, active) with the robot in the last slot; ``scratch`` =
    (planned, plan_state, plan_rest, new_vel, feasible); ``obst``/``params`` as in
    :func:`falcon.sim.crowd.orca.pack_args` / ``params_args`` (dt is ``params[4]``);
    ``robot``, ``with_grid`` and ``with_robot`` as in :func:`~falcon.sim.crowd.robot_agent.orca_humans`.
    """
    path, n_pts, g1, speed, wp, phase, rest_left = plan
    waypoint_radius, goal_radius, on_plan_tol = behaviour
    pos, vel, pref, radius, max_speed, active = orca_state
    planned, plan_state, plan_rest, new_vel, feasible = scratch
    dt = params[4]
    for m in range(m_humans):
        if not active[b, m]:
            continue
        qx, qy, qi, qp, qr = _advance(path[b, m], n_pts[b, m], g1[b, m], pos[b, m, 0], pos[b, m, 1],
                                      wp[b, m], phase[b, m], rest_left[b, m], speed[b, m], dt)
        planned[b, m, 0] = qx
        planned[b, m, 1] = qy
        plan_state[b, m, 0] = qi
        plan_state[b, m, 1] = qp
        plan_rest[b, m] = qr
        pref[b, m, 0] = (qx - pos[b, m, 0]) / dt
        pref[b, m, 1] = (qy - pos[b, m, 1]) / dt
    orca_humans(b, m_humans, orca_state, new_vel, feasible, robot, set_ids, obst, params, with_grid, with_robot)
    for m in range(m_humans):
        if not active[b, m]:
            continue
        px = pos[b, m, 0] + new_vel[b, m, 0] * dt
        py = pos[b, m, 1] + new_vel[b, m, 1] * dt
        old_phase = phase[b, m]
        pos[b, m, 0] = px
        pos[b, m, 1] = py
        vel[b, m, 0] = new_vel[b, m, 0]
        vel[b, m, 1] = new_vel[b, m, 1]
        on_plan = np.hypot(px - planned[b, m, 0], py - planned[b, m, 1]) <= on_plan_tol
        if on_plan or old_phase == REST:
            # The plan happened (a rest runs out whether or not the human is jostled).
            wp[b, m] = plan_state[b, m, 0]
            phase[b, m] = plan_state[b, m, 1]
            rest_left[b, m] = plan_rest[b, m]
            if on_plan:
                continue
        p = phase[b, m]
        if p != WALK_TO_GOAL1 and p != WALK_TO_GOAL2:
            continue
        # Pushed off the plan: pass waypoints and goals by proximity instead.
        goal = g1[b, m] if p == WALK_TO_GOAL1 else n_pts[b, m] - 1
        reach = max(waypoint_radius, speed[b, m] * dt)
        i = wp[b, m]
        while i < goal and np.hypot(px - path[b, m, i, 0], py - path[b, m, i, 1]) <= reach:
            i += 1
        wp[b, m] = i
        if i == goal and np.hypot(px - path[b, m, i, 0], py - path[b, m, i, 1]) <= goal_radius:
            phase[b, m] = p + 1


@functools.cache
def _make_step(parallel, with_grid, with_robot):
    """The crowd step kernel; its flags are compile-time constants (each kernel compiled on first use)."""
    loop = nb.prange if parallel else range

    def crowd_step(m_humans, plan, behaviour, orca_state, scratch, set_ids, obst, params, robot):
        for b in loop(orca_state[0].shape[0]):
            _crowd_env(b, m_humans, plan, behaviour, orca_state, scratch, set_ids, obst, params, robot,
                       with_grid, with_robot)

    return nb.njit(cache=True, parallel=parallel)(crowd_step)


@nb.njit(cache=True)
def _futures(path, n_pts, g1, speed, wp, phase, rest_left, pos, mask, horizon, dt, out):
    for b in range(pos.shape[0]):
        for m in range(mask.shape[1]):
            if not mask[b, m]:
                out[b, m] = 0.0
                continue
            px, py, i, p, r = pos[b, m, 0], pos[b, m, 1], wp[b, m], phase[b, m], rest_left[b, m]
            for k in range(horizon):
                px, py, i, p, r = _advance(path[b, m], n_pts[b, m], g1[b, m], px, py, i, p, r, speed[b, m], dt)
                out[b, m, k, 0] = px
                out[b, m, k, 1] = py


class Crowd:
    """All humans of ``num_envs`` sub-environments (at most ``max_humans`` each), arrays in and out.

    Attributes (views, updated in place): ``positions`` (B, M, 2) m, ``velocities``
    (B, M, 2) m/s, ``mask`` (B, M) bool (present humans), ``phase`` (B, M)
    (0 walking to goal 1, 1 resting, 2 walking to goal 2, 3 done), ``speeds``
    (B, M) m/s, ``goals`` (B, M, 3, 2) start, goal 1, goal 2, ``distracted`` (B, M)
    bool (humans who ignore the robot under ``avoid_robot``).
    """

    def __init__(self, num_envs: int, max_humans: int = 6, cfg: CrowdConfig | None = None):
        if not (isinstance(num_envs, (int, np.integer)) and num_envs >= 1):
            raise FalconInputError(f"must be an integer >= 1, got {num_envs!r}", field="crowd.num_envs")
        if not (isinstance(max_humans, (int, np.integer)) and max_humans >= 0):
            raise FalconInputError(f"must be an integer >= 0, got {max_humans!r}", field="crowd.max_humans")
        self.cfg = cfg or CrowdConfig()
        b, m = int(num_envs), int(max_humans)
        self.num_envs, self.max_humans = b, m
        n = m + 1  # the last ORCA slot is the robot (active only with avoid_robot)
        self._pos = np.zeros((b, n, 2))
        self._vel = np.zeros((b, n, 2))
        self._pref = np.zeros((b, n, 2))
        self._radius = np.full((b, n), self.cfg.human_radius)
        self._radius[:, m] = self.cfg.robot_radius
        self._max_speed = np.zeros((b, n))
        self._active = np.zeros((b, n), bool)
        self._new_vel = np.zeros((b, n, 2))
        self._feasible = np.ones((b, n), bool)
        self._distracted = np.zeros((b, n), bool)  # the robot's slot is never distracted
        self._seen_vel = np.zeros((b, n, 2))
        self._seen_feasible = np.ones((b, n), bool)
        self._planned = np.zeros((b, n, 2))
        self._plan_state = np.zeros((b, n, 2), np.int64)
        self._plan_rest = np.zeros((b, n))
        self.speeds = np.zeros((b, m))
        self.rest = np.zeros((b, m))  # s, drawn rest at goal 1
        self.rest_left = np.zeros((b, m))
        self.phase = np.full((b, m), DONE, np.int64)
        self.waypoint = np.zeros((b, m), np.int64)
        self.goal1_index = np.zeros((b, m), np.int64)
        self.path_len = np.ones((b, m), np.int64)
        self.path = np.zeros((b, m, 4, 2))
        self.goals = np.zeros((b, m, 3, 2))
        self._sets: list[ObstacleSet | None] = [None] * b
        self._pack = EMPTY_PACK
        self._set_index = np.full(b, -1, np.int64)
        self._robot_prev = np.zeros((b, 2))
        self._robot_prev_valid = np.zeros(b, bool)
        self._human_grids: dict[int, tuple] = {}  # id(navgrid) -> (navgrid, grid eroded for humans)
        self._legs: OrderedDict[tuple, np.ndarray] = OrderedDict()  # (id(navgrid), a, b) -> leg, LRU

    # --- views ---------------------------------------------------------------------
    @property
    def positions(self) -> np.ndarray:
        return self._pos[:, : self.max_humans]

    @property
    def velocities(self) -> np.ndarray:
        return self._vel[:, : self.max_humans]

    @property
    def mask(self) -> np.ndarray:
        return self._active[:, : self.max_humans]

    @property
    def distracted(self) -> np.ndarray:
        return self._distracted[:, : self.max_humans]

    def planned_path(self, env: int, human: int) -> np.ndarray:
        """``(K, 2)`` the human's full planned polyline start -> goal 1 -> goal 2."""
        return np.concatenate([self.goals[env, human, :1], self.path[env, human, : self.path_len[env, human]]])

    # --- reset ---------------------------------------------------------------------
    def reset(self, env_ids, navgrids: Sequence, obstacle_sets: Sequence, waypoints: Sequence,
              speeds: Sequence, rng: np.random.Generator, distracted: Sequence | None = None) -> None:
        """Start new episodes in sub-environments ``env_ids`` only.

        ``navgrids[i]``, ``obstacle_sets[i]`` (an :class:`ObstacleSet` or ``None``),
        ``waypoints[i]`` ``(n_i, 3, 2)`` (start, goal 1, goal 2 per human, metres)
        and ``speeds[i]`` ``(n_i,)`` (m/s) belong to ``env_ids[i]``. Rest times are
        drawn from ``rng``. ``distracted[i]`` ``(n_i,)`` bool marks the humans who
        ignore the robot (None: none does).
        """
        env_ids = np.asarray(env_ids, dtype=np.int64).reshape(-1)
        k = len(env_ids)
        if distracted is None:
            distracted = [np.zeros(len(w), bool) for w in waypoints]
        if any(len(x) != k for x in (navgrids, obstacle_sets, waypoints, speeds, distracted)):
            raise FalconInputError(f"navgrids, obstacle_sets, waypoints, speeds and distracted need one entry per env "
                                   f"({k})", field="crowd.reset")
        if k and (env_ids.min() < 0 or env_ids.max() >= self.num_envs):
            raise FalconInputError(f"env ids must lie in 0..{self.num_envs - 1}, got {env_ids.tolist()}",
                                   field="crowd.reset.env_ids")
        lo, hi = self.cfg.rest_range_s
        m_max = self.max_humans
        for e, grid, obst, wps, spd, away in zip(env_ids, navgrids, obstacle_sets, waypoints, speeds, distracted):
            wps = np.asarray(wps, dtype=np.float64).reshape(-1, 3, 2)
            spd = np.asarray(spd, dtype=np.float64).reshape(-1)
            away = np.asarray(away, dtype=bool).reshape(-1)
            n = len(wps)
            if n > m_max or len(spd) != n or not np.all(spd > 0):
                raise FalconInputError(f"env {e}: {n} humans (max {m_max}) need {n} speeds > 0 m/s, got {spd.tolist()}",
                                       field="crowd.reset.waypoints")
            if len(away) != n:
                raise FalconInputError(f"env {e}: {n} humans need {n} distracted flags, got {len(away)}",
                                       field="crowd.reset.distracted")
            paths = [self._plan(grid, w) for w in wps]
            need = max([len(a) + len(b) for a, b in paths], default=1)
            if need > self.path.shape[2]:
                grown = np.zeros(self.path.shape[:2] + (need, 2))
                grown[:, :, : self.path.shape[2]] = self.path
                self.path = grown
            self._active[e, :m_max] = False
            self._pos[e, :m_max] = 0.0
            self._vel[e] = 0.0
            self.phase[e] = DONE
            self.speeds[e] = 0.0
            self.goals[e] = 0.0
            self.path[e] = 0.0
            self.path_len[e] = 1
            self.goal1_index[e] = 0
            self.waypoint[e] = 0
            self._distracted[e] = False
            rest = rng.uniform(lo, hi, n) if n else np.zeros(0)
            for h, (a, b) in enumerate(paths):
                self.path[e, h, : len(a)] = a
                self.path[e, h, len(a): len(a) + len(b)] = b
                self.goal1_index[e, h] = len(a) - 1
                self.path_len[e, h] = len(a) + len(b)
            self._active[e, :n] = True
            self._pos[e, :n] = wps[:, 0]
            self.goals[e, :n] = wps
            self.speeds[e, :n] = spd
            self._max_speed[e, :n] = spd * self.cfg.max_speed_factor
            self.rest[e, :n] = rest
            self.rest_left[e, :n] = rest
            self.phase[e, :n] = WALK_TO_GOAL1
            self._distracted[e, :n] = away
            self._sets[e] = obst
            self._robot_prev_valid[e] = False
        self._repack()

    def _human_grid(self, grid):
        """The scene's grid eroded by the human radius plus ``path_clearance`` (cached per grid)."""
        hit = self._human_grids.get(id(grid))
        if hit is None or hit[0] is not grid:
            from falcon.sim.navigation.navgrid import NavGrid

            human = NavGrid.from_free_mask(grid.free, grid.origin, grid.cell,
                                           robot_radius=self.cfg.human_radius + self.cfg.path_clearance,
                                           floor_z=grid.floor_z)
            hit = self._human_grids[id(grid)] = (grid, human)
        return hit[1]

    def preplan(self, grid, waypoints) -> None:
        """Plans (and keeps) the legs of humans ``waypoints`` ``(n, 3, 2)`` on ``grid`` ahead of the reset that needs them."""
        for wps in np.asarray(waypoints, dtype=np.float64).reshape(-1, 3, 2):
            self._plan(grid, wps)

    def _plan(self, grid, wps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Waypoints after the start to goal 1, and after goal 1 to goal 2 (each ends on its goal).

        Paths are planned for the human's disc (plus ``path_clearance``) so that ORCA's
        obstacle lines rarely have to push a human off its path; where that grid has
        no path (a start near a wall, a narrow door) the robot's grid is used.
        """
        legs = []
        for a, b in ((wps[0], wps[1]), (wps[1], wps[2])):
            key = (id(grid), *a.tolist(), *b.tolist())
            leg = self._legs.get(key)
            if leg is None:
                leg = self._plan_leg(grid, a, b)
                self._legs[key] = leg
                if self.cfg.path_cache_size is not None and len(self._legs) > self.cfg.path_cache_size:
                    self._legs.popitem(last=False)
            else:
                self._legs.move_to_end(key)
            legs.append(leg)
        return legs[0], legs[1]

    def _plan_leg(self, grid, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Waypoints after ``a`` up to ``b`` (ends exactly on ``b``)."""
        path = np.zeros((0, 2))
        if grid is not None:
            path = self._human_grid(grid).shortest_path(a, b)
            if len(path) == 0:
                path = grid.shortest_path(a, b)
        if len(path) == 0:
            log.warning("crowd: no navigable path %s -> %s; the human walks straight", a.tolist(), b.tolist())
            path = np.stack([a, b])
        leg = np.asarray(path[1:], dtype=np.float64).copy()
        leg[-1] = b
        return leg

    def _repack(self) -> None:
        """Pack the obstacle sets in use; rebuilt only when a set not yet packed appears."""
        packed = {id(s): i for i, s in enumerate(self._pack.sets)}
        if any(s is not None and id(s) not in packed for s in self._sets):
            unique = {id(s): s for s in self._sets if s is not None}
            self._pack = ObstaclePack.from_sets(list(unique.values())) if unique else EMPTY_PACK
            packed = {id(s): i for i, s in enumerate(self._pack.sets)}
        self._set_index[:] = [packed[id(s)] if s is not None else -1 for s in self._sets]

    # --- step ----------------------------------------------------------------------
    def step(self, dt: float | None = None, robot_pos: np.ndarray | None = None,
             robot_vel: np.ndarray | None = None) -> None:
        """Advance every human by ``dt`` seconds (default ``cfg.dt``).

        ``robot_pos`` (B, 2) is used when ``cfg.avoid_robot``: the robot becomes an
        ORCA agent with velocity ``robot_vel`` (B, 2) or, if not given, its
        displacement since the previous step over ``dt``.
        """
        dt = float(self.cfg.dt if dt is None else dt)
        if not dt > 0:
            raise FalconInputError(f"dt must be > 0 s, got {dt}", field="crowd.step.dt")
        m = self.max_humans
        use_robot = self.cfg.avoid_robot and robot_pos is not None
        if use_robot:
            rp = np.asarray(robot_pos, dtype=np.float64).reshape(self.num_envs, 2)
            if robot_vel is None:
                rv = np.where(self._robot_prev_valid[:, None], (rp - self._robot_prev) / dt, 0.0)
            else:
                rv = np.asarray(robot_vel, dtype=np.float64).reshape(self.num_envs, 2)
            self._pos[:, m] = rp
            self._vel[:, m] = rv
            self._pref[:, m] = rv
            self._max_speed[:, m] = np.linalg.norm(rv, axis=1)
            self._robot_prev[:] = rp
            self._robot_prev_valid[:] = True
        self._active[:, m] = use_robot
        kernel = _make_step(bool(self.cfg.parallel), uses_grid(self.cfg.orca, m + 1), bool(use_robot))
        plan = (self.path, self.path_len, self.goal1_index, self.speeds, self.waypoint, self.phase, self.rest_left)
        behaviour = (float(self.cfg.waypoint_radius), float(self.cfg.goal_radius), _ON_PLAN_TOL)
        orca_state = (self._pos, self._vel, self._pref, self._radius, self._max_speed, self._active)
        scratch = (self._planned, self._plan_state, self._plan_rest, self._new_vel, self._feasible)
        robot = (self._distracted, float(self.cfg.robot_responsibility), self._seen_vel, self._seen_feasible)
        kernel(m, plan, behaviour, orca_state, scratch, self._set_index, pack_args(self._pack),
               params_args(self.cfg.orca, dt), robot)

    # --- futures -------------------------------------------------------------------
    def futures(self, horizon: int, dt: float | None = None) -> np.ndarray:
        """``(B, M, horizon, 2)`` planned positions at ``t + k dt``, k = 1..horizon (world frame).

        Follows each human's path at its speed with its remaining rest, ignoring
        future avoidance; zeros where ``mask`` is False.
        """
        dt = float(self.cfg.dt if dt is None else dt)
        if not (isinstance(horizon, (int, np.integer)) and horizon >= 1) or not dt > 0:
            raise FalconInputError(f"need horizon >= 1 and dt > 0, got {horizon!r}, {dt!r}", field="crowd.futures")
        out = np.zeros((self.num_envs, self.max_humans, int(horizon), 2))
        _futures(self.path, self.path_len, self.goal1_index, self.speeds, self.waypoint, self.phase, self.rest_left,
                 self._pos, self.mask, int(horizon), dt, out)
        return out

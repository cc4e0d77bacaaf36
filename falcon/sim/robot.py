"""The robot: a disc driven by discrete actions or velocity commands that slides along walls (SPEC §1), and human contact.

Discrete actions (``env.action=discrete``, the paper's): 0 STOP, 1 FORWARD,
2 TURN_LEFT, 3 TURN_RIGHT. Velocity commands (``env.action=velocity``): one
``[v, ω]`` (m/s, rad/s) per step, integrated as a unicycle over ``dt`` with the
midpoint rule (each sub-step turns half its ω·h, moves v·h along the heading,
turns the other half). A move is cut into sub-steps of at most
``RobotConfig.substep`` metres; each sub-step that would leave the navigable cells
(the grid is already eroded by the robot radius, so the centre must stay on them)
keeps only its part tangential to the obstacle, as Habitat's ``allow_sliding``
does, and raises the step's static-collision flag. The obstacle normal is the
gradient of the grid's clearance field (distance to the nearest obstacle), with
axis-aligned moves as the fallback where that gradient is flat. The robot never
ends a step on a non-navigable cell it did not start on.

All B sub-environments are stepped together: their grids are packed once into
flat arrays (:class:`RobotMotion`) and one compiled (numba) loop moves every
robot, whichever scene it is in.

>>> import numpy as np
>>> from falcon.sim.navigation.navgrid import NavGrid
>>> free = np.ones((60, 60), bool)
>>> grid = NavGrid.from_free_mask(free, origin=(0.0, 0.0), cell=0.05)
>>> poses, slid = step_robot(np.array([[1.5, 1.5, 0.0]]), np.array([FORWARD]), [grid], np.array([0]), RobotConfig())
>>> poses.round(3).tolist(), slid.tolist()
([[1.75, 1.5, 0.0]], [False])
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from scipy import ndimage

from falcon.errors import FalconInputError

STOP, FORWARD, TURN_LEFT, TURN_RIGHT = 0, 1, 2, 3
NUM_ACTIONS = 4
# Gaussian sigma (cells) of the clearance smoothing behind obstacle normals.
_NORMAL_SMOOTHING_CELLS = 2.0
# Tangential part (fraction of a sub-step) below which a blocked sub-step is not nudged along the wall.
_NUDGE_MIN_TANGENT = 0.05


@dataclass(frozen=True)
class RobotConfig:
    """Robot body and action sizes (SPEC §1 defaults)."""

    radius: float = 0.25  # m, disc radius; the navigation grid must be eroded by this much
    forward_step: float = 0.25  # m moved by FORWARD
    turn_angle_deg: float = 10.0  # degrees turned by TURN_LEFT / TURN_RIGHT
    dt: float = 0.25  # s of simulated time per step (speed = forward_step / dt)
    substep: float = 0.025  # m, longest sub-step of a forward move checked against the grid

    def __post_init__(self) -> None:
        for name in ("radius", "forward_step", "turn_angle_deg", "dt", "substep"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise FalconInputError(f"must be a positive number, got {value!r}", path="robot config", field=name)
        if self.turn_angle_deg > 180:
            raise FalconInputError(
                f"must be in (0, 180] degrees, got {self.turn_angle_deg}", path="robot config", field="turn_angle_deg"
            )
        if self.substep > self.forward_step:
            raise FalconInputError(
                f"must be <= forward_step ({self.forward_step} m), got {self.substep}", path="robot config", field="substep"
            )

    @property
    def speed(self) -> float:
        """Forward speed (m/s)."""
        return self.forward_step / self.dt

    @property
    def turn_rate(self) -> float:
        """Turn rate of TURN_LEFT / TURN_RIGHT (rad/s): the default angular speed bound of velocity control."""
        return math.radians(self.turn_angle_deg) / self.dt


def _wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles to [-pi, pi)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


class RobotMotion:
    """The navigation grids of a batch's scenes packed for vectorised robot steps.

    Build once per set of grids (the env does it at construction); :func:`step_robot`
    keeps a small cache of these for callers that pass the list every step.
    """

    def __init__(self, navgrids, cfg: RobotConfig):
        self.cfg = cfg
        self.navgrids = list(navgrids)
        if not self.navgrids:
            raise FalconInputError("needs at least one navigation grid", field="navgrids")
        for k, g in enumerate(self.navgrids):
            # The disc is only kept off obstacles if the grid was eroded by its radius.
            if abs(g.robot_radius - cfg.radius) > 1e-6:
                raise FalconInputError(
                    f"navigation grid {k} is eroded by {g.robot_radius} m but the robot radius is {cfg.radius} m; "
                    "build the grid with robot_radius equal to the robot's",
                    path="robot config",
                    field="radius",
                )
        shapes = np.array([g.navigable.shape for g in self.navgrids], dtype=np.int64)
        self.ny, self.nx = shapes[:, 0], shapes[:, 1]
        self.offset = np.concatenate([[0], np.cumsum(self.ny * self.nx)[:-1]])
        self.origin = np.stack([np.asarray(g.origin, dtype=np.float64) for g in self.navgrids])
        self.cell = np.array([g.cell for g in self.navgrids], dtype=np.float64)
        self.navigable = np.concatenate([g.navigable.ravel() for g in self.navgrids])
        self.normal = np.concatenate([_obstacle_normals(g) for g in self.navgrids])

    def step(self, poses, actions, scene_index) -> tuple[np.ndarray, np.ndarray]:
        """Apply one action per sub-environment: see :func:`step_robot`."""
        poses = np.asarray(poses, dtype=np.float64)
        actions = np.asarray(actions).astype(np.int64).reshape(-1)
        scene = np.asarray(scene_index).astype(np.int64).reshape(-1)
        if poses.ndim != 2 or poses.shape[1] != 3 or len(actions) != len(poses) or len(scene) != len(poses):
            raise ValueError(
                f"expected poses (B, 3), actions (B,), scene_index (B,); got {poses.shape}, {actions.shape}, {scene.shape}"
            )
        if np.any((actions < 0) | (actions >= NUM_ACTIONS)):
            raise ValueError(f"actions must be in 0..{NUM_ACTIONS - 1}, got {np.unique(actions).tolist()}")
        if np.any((scene < 0) | (scene >= len(self.navgrids))):
            raise ValueError(f"scene_index must be in 0..{len(self.navgrids) - 1}, got {np.unique(scene).tolist()}")
        out = poses.copy()
        turn = math.radians(self.cfg.turn_angle_deg)
        dyaw = turn * (actions == TURN_LEFT) - turn * (actions == TURN_RIGHT)
        out[:, 2] = np.where(dyaw != 0, _wrap_angle(out[:, 2] + dyaw), out[:, 2])
        slid = np.zeros(len(poses), dtype=bool)
        fwd = np.flatnonzero(actions == FORWARD)
        if len(fwd):
            out[fwd, :2], slid[fwd] = self._forward(poses[fwd, :2], poses[fwd, 2], scene[fwd])
        return out, slid

    def step_velocity(self, poses, velocity, scene_index) -> tuple[np.ndarray, np.ndarray]:
        """Drive each robot at ``velocity`` (B, 2) ``[v m/s, ω rad/s]`` for ``cfg.dt`` (see the module docstring).

        ``poses`` (B, 3), ``scene_index`` (B,). The command is taken as given (the
        simulator clips it to its bounds first); ``v`` must be >= 0. Each robot's move is cut into
        ``ceil(v·dt / substep)`` sub-steps, so its path depends on its own command
        only. Returns the new poses (yaw wrapped to [-π, π)) and ``slid`` (B,) bool,
        True where a sub-step was blocked (the static-collision flag).
        """
        poses = np.ascontiguousarray(poses, dtype=np.float64)
        velocity = np.ascontiguousarray(velocity, dtype=np.float64)
        scene = np.asarray(scene_index).astype(np.int64).reshape(-1)
        if poses.ndim != 2 or poses.shape[1] != 3 or velocity.shape != (len(poses), 2) or len(scene) != len(poses):
            raise ValueError(
                f"expected poses (B, 3), velocity (B, 2), scene_index (B,); got {poses.shape}, {velocity.shape}, {scene.shape}"
            )
        if not np.isfinite(velocity).all():
            raise ValueError(f"velocity must be finite, got {velocity[~np.isfinite(velocity).all(axis=1)].tolist()}")
        if np.any((scene < 0) | (scene >= len(self.navgrids))):
            raise ValueError(f"scene_index must be in 0..{len(self.navgrids) - 1}, got {np.unique(scene).tolist()}")
        if np.any(velocity[:, 0] < 0):
            raise ValueError(f"v must be >= 0 (the robot does not reverse), got {velocity[velocity[:, 0] < 0, 0].tolist()}")
        length = velocity[:, 0] * self.cfg.dt
        turn = velocity[:, 1] * self.cfg.dt
        n_sub = np.maximum(1, np.ceil(length / self.cfg.substep - 1e-9)).astype(np.int64)
        xy = np.empty((len(poses), 2))
        slid = np.empty(len(poses), dtype=bool)
        _move_kernel(poses[:, :2].copy(), poses[:, 2].copy(), length, turn, n_sub, scene, self.navigable, self.normal,
                     self.origin, self.cell, self.nx, self.ny, self.offset, xy, slid)
        return np.concatenate([xy, _wrap_angle(poses[:, 2] + turn)[:, None]], axis=1), slid

    def _forward(self, xy: np.ndarray, yaw: np.ndarray, scene: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n_sub = max(1, math.ceil(self.cfg.forward_step / self.cfg.substep - 1e-9))
        n = len(xy)
        new = np.empty_like(xy)
        slid = np.empty(n, dtype=bool)
        _move_kernel(
            np.ascontiguousarray(xy), np.ascontiguousarray(yaw), np.full(n, self.cfg.forward_step), np.zeros(n),
            np.full(n, n_sub, dtype=np.int64), scene, self.navigable, self.normal, self.origin, self.cell, self.nx,
            self.ny, self.offset, new, slid,
        )
        return new, slid


@numba.njit(cache=True)
def _cell_index(x, y, s, origin, cell, nx, ny, offset):
    """Index of the cell under (x, y) in the packed grids (grid ``s``); -1 off the grid."""
    ix = math.floor((x - origin[s, 0]) / cell[s])
    iy = math.floor((y - origin[s, 1]) / cell[s])
    if ix < 0 or iy < 0 or ix >= nx[s] or iy >= ny[s]:
        return -1
    return offset[s] + iy * nx[s] + ix


@numba.njit(cache=True)
def _move_kernel(xy, yaw, length, turn, n_sub, scene, navigable, normal, origin, cell, nx, ny, offset, out, slid):
    """Moves of ``length[b]`` m turning by ``turn[b]`` rad, in ``n_sub[b]`` sub-steps, with sliding.

    FORWARD is ``turn = 0``; a velocity command ``length = v·dt, turn = ω·dt``.
    Sub-step k moves ``length / n`` along ``yaw + (k + ½)·turn / n`` (the midpoint
    rule: half its turn before the move, half after); the caller turns the pose.
    A blocked sub-step takes the first navigable candidate of: its part tangential
    to the obstacle; that part nudged away from the wall (a staircase boundary,
    where a wall lies at an angle to the grid, can clip the tangent on a cell
    corner); the larger axis part; the smaller axis part. None: the robot stays
    for that sub-step. (One kernel for both controls: a helper taking the grid
    arrays cost ~40 % in array reference counting.)
    """
    for b in range(xy.shape[0]):
        s = scene[b]
        px, py = xy[b, 0], xy[b, 1]
        n = n_sub[b]
        h = length[b] / n
        dyaw = turn[b] / n
        hit = False
        for k in range(n if h > 0.0 else 0):
            heading = yaw[b] + (k + 0.5) * dyaw
            dx, dy = h * math.cos(heading), h * math.sin(heading)
            i = _cell_index(px + dx, py + dy, s, origin, cell, nx, ny, offset)
            if i >= 0 and navigable[i]:
                px, py = px + dx, py + dy
                continue
            hit = True
            j = _cell_index(px, py, s, origin, cell, nx, ny, offset)
            nxv, nyv = (normal[j, 0], normal[j, 1]) if j >= 0 else (0.0, 0.0)
            into = min(dx * nxv + dy * nyv, 0.0)
            tx, ty = dx - into * nxv, dy - into * nyv
            ux, uy = 0.0, 0.0
            # Nudge only a real slide: head-on (no tangent) it would back the robot off the wall.
            if tx * tx + ty * ty > (_NUDGE_MIN_TANGENT * h) ** 2:
                ux, uy = tx + 0.5 * cell[s] * nxv, ty + 0.5 * cell[s] * nyv
                un = math.hypot(ux, uy)
                if un > h:
                    ux, uy = ux * h / un, uy * h / un
            if abs(dx) >= abs(dy):
                ax, ay, bx, by = dx, 0.0, 0.0, dy
            else:
                ax, ay, bx, by = 0.0, dy, dx, 0.0
            for cx, cy in ((tx, ty), (ux, uy), (ax, ay), (bx, by)):
                if cx == 0.0 and cy == 0.0:
                    continue
                i = _cell_index(px + cx, py + cy, s, origin, cell, nx, ny, offset)
                if i >= 0 and navigable[i]:
                    px, py = px + cx, py + cy
                    break
        out[b, 0], out[b, 1] = px, py
        slid[b] = hit


def _obstacle_normals(grid) -> np.ndarray:
    """(ny*nx, 2) unit vectors [x, y] pointing away from the nearest obstacle (0 where flat).

    The gradient of the clearance field (distance to the nearest non-free cell) is
    the outward normal of the nearest obstacle surface.
    """
    # Smoothed over a few cells so a wall at a shallow angle to the grid has its own
    # normal, not the staircase step's.
    smooth = ndimage.gaussian_filter(np.asarray(grid.clearance, dtype=np.float64), sigma=_NORMAL_SMOOTHING_CELLS, mode="nearest")
    gy, gx = np.gradient(smooth)
    g = np.stack([gx.ravel(), gy.ravel()], axis=-1)
    norm = np.linalg.norm(g, axis=1, keepdims=True)
    return np.divide(g, norm, out=np.zeros_like(g), where=norm > 1e-9)


# Packed grids for step_robot callers that pass the same list every step; the
# entry holds the grids themselves so their ids stay unique while cached.
_MOTION_CACHE: dict[tuple, RobotMotion] = {}
_MOTION_CACHE_SIZE = 4


def step_robot(poses, actions, navgrids, scene_index, cfg: RobotConfig) -> tuple[np.ndarray, np.ndarray]:
    """Step B robots one action each.

    ``poses`` (B, 3) world x, y (m), yaw (rad, CCW from +x); ``actions`` (B,) in 0..3;
    ``navgrids`` the grids of the scenes, ``scene_index`` (B,) which grid each robot
    is on. Returns the new poses (B, 3) and ``slid`` (B,) bool, True where a forward
    step hit an obstacle (the static-collision flag).
    """
    key = (tuple(id(g) for g in navgrids), cfg)
    motion = _MOTION_CACHE.get(key)
    if motion is None:
        motion = RobotMotion(navgrids, cfg)
        if len(_MOTION_CACHE) >= _MOTION_CACHE_SIZE:
            _MOTION_CACHE.pop(next(iter(_MOTION_CACHE)))
        _MOTION_CACHE[key] = motion
    return motion.step(poses, actions, scene_index)


def swept_min_distance(p0, p1, q0, q1) -> np.ndarray:
    """Smallest centre distance over a step in which the robot moves p0->p1 and each human q0->q1.

    Both move at constant velocity over the step, so the relative position is
    linear in time and its minimum norm has a closed form. ``p0``, ``p1`` (B, 2);
    ``q0``, ``q1`` (B, M, 2); returns (B, M) metres.
    """
    p0 = np.asarray(p0, dtype=np.float64)[:, None, :]
    p1 = np.asarray(p1, dtype=np.float64)[:, None, :]
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    r0 = q0 - p0
    dv = (q1 - q0) - (p1 - p0)
    vv = (dv * dv).sum(axis=-1)
    t = np.clip(np.divide(-(r0 * dv).sum(axis=-1), vv, out=np.zeros_like(vv), where=vv > 1e-18), 0.0, 1.0)
    return np.linalg.norm(r0 + t[..., None] * dv, axis=-1)


def human_collisions(p0, p1, q0, q1, mask, robot_radius: float = 0.25, human_radius: float = 0.3) -> np.ndarray:
    """(B, M) bool: the robot disc touched human m at some time during the step (swept check).

    Contact is a centre distance below ``robot_radius + human_radius`` (m) at any
    time of the step; absent humans (``mask`` False) never collide.
    """
    return (swept_min_distance(p0, p1, q0, q1) < robot_radius + human_radius) & np.asarray(mask, dtype=bool)

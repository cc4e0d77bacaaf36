"""Per-episode navigation metrics of SPEC §8, on numpy arrays.

The functions take one value per episode (any leading shape) and broadcast, so
a whole evaluation is scored in one call. :class:`EpisodeMetricsAccumulator`
keeps the running sums for B sub-environments; the env updates it once per step
with arrays and reads the metrics of the episodes that end.

Definitions (the authors' release, with its STL step length fixed):

- success: STOP called while the geodesic distance to the goal is < 0.2 m;
- SPL = S · ℓ* / max(ℓ*, ℓ), ℓ* the geodesic start distance, ℓ the path walked;
- STL = S · T* / max(T*, T), T* = ℓ* / robot speed, T = steps · dt with every
  step counted, the final STOP included (as the release counts T), so a straight
  optimal run of n forward steps scores n / (n + 1);
- PSC = share of the episode's steps after which every human is >= 1.0 m away
  (centre to centre); 1.0 for an episode with no humans or no steps;
- H-Coll = 1 if the robot touched a human (centre distance < 0.25 + 0.3 m).

>>> import numpy as np
>>> float(spl(np.array(True), 5.0, 5.0)), float(stl(np.array(True), 5.0, 25, robot_speed=1.0, dt=0.25))
(1.0, 0.8)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from falcon import keys
from falcon.errors import FalconInputError

# The names this module computes, written under ``keys.EPISODE_METRICS`` (falcon/keys.py names them; the env adds
# ``episode_index``).
METRICS = tuple(name for name in keys.METRIC_NAMES if name != "episode_index")


@dataclass(frozen=True)
class MetricsConfig:
    """Thresholds and timing behind the metrics; defaults are SPEC §1/§8."""

    success_distance: float = 0.2  # m, geodesic distance to the goal under which STOP succeeds
    personal_space: float = 1.0  # m, centre distance every human must keep for a step to count in PSC
    collision_distance: float = 0.55  # m, centre distance below which robot and human touch (0.25 + 0.3)
    robot_speed: float = 1.0  # m/s, forward step / dt, for T* in STL
    dt: float = 0.25  # s, simulated time per step, for T in STL

    def __post_init__(self) -> None:
        for name in ("success_distance", "personal_space", "collision_distance", "robot_speed", "dt"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise FalconInputError(f"must be a positive number, got {value!r}", path="metrics config", field=name)


def is_success(stop_called, geodesic_to_goal, success_distance: float = 0.2) -> np.ndarray:
    """True where STOP was called within ``success_distance`` (m, geodesic) of the goal."""
    return np.asarray(stop_called, dtype=bool) & (np.asarray(geodesic_to_goal, dtype=np.float64) < success_distance)


def spl(success, shortest_path, path_length) -> np.ndarray:
    """Success weighted by path length: S · ℓ* / max(ℓ*, ℓ); 0 for a failed episode."""
    s = np.asarray(success, dtype=np.float64)
    ls = np.asarray(shortest_path, dtype=np.float64)
    lp = np.asarray(path_length, dtype=np.float64)
    denom = np.maximum(ls, lp)
    # A zero-length optimum walked with zero length is a perfect run, not 0/0.
    ratio = np.divide(ls, denom, out=np.ones(np.broadcast(ls, lp).shape), where=denom > 0)
    return s * ratio


def stl(success, shortest_path, num_steps, robot_speed: float = 1.0, dt: float = 0.25) -> np.ndarray:
    """Success weighted by time length: S · T* / max(T*, T), T* = ℓ*/speed (s), T = steps·dt (s).

    ``num_steps`` counts every step of the episode, the final STOP included.
    """
    t_opt = np.asarray(shortest_path, dtype=np.float64) / robot_speed
    t_taken = np.asarray(num_steps, dtype=np.float64) * dt
    return spl(success, t_opt, t_taken)


def psc(safe_steps, num_steps) -> np.ndarray:
    """Personal-space compliance: safe steps / steps, 1.0 where the episode has no steps."""
    safe = np.asarray(safe_steps, dtype=np.float64)
    n = np.asarray(num_steps, dtype=np.float64)
    return np.divide(safe, n, out=np.ones(np.broadcast(safe, n).shape), where=n > 0)


def path_length(positions, step_mask=None) -> np.ndarray:
    """Length (m) of the path through ``positions`` ``(..., T+1, 2)``.

    ``step_mask`` ``(..., T)`` marks the moves that belong to the episode (padding False).
    """
    pos = np.asarray(positions, dtype=np.float64)
    seg = np.linalg.norm(np.diff(pos, axis=-2), axis=-1)
    if step_mask is not None:
        seg = np.where(np.asarray(step_mask, dtype=bool), seg, 0.0)
    return seg.sum(axis=-1)


def safe_steps(human_dist, human_mask, personal_space: float = 1.0, step_mask=None) -> np.ndarray:
    """Count the steps after which every present human is >= ``personal_space`` m away.

    ``human_dist`` ``(..., T, M)`` centre distances, ``human_mask`` ``(..., T, M)`` or
    ``(..., M)`` True where the human exists, ``step_mask`` ``(..., T)`` for padding.
    """
    dist = np.asarray(human_dist, dtype=np.float64)
    mask = np.asarray(human_mask, dtype=bool)
    if mask.ndim == dist.ndim - 1:
        mask = mask[..., None, :]
    safe = np.all((dist >= personal_space) | ~mask, axis=-1)
    if step_mask is not None:
        safe &= np.asarray(step_mask, dtype=bool)
    return safe.sum(axis=-1)


def human_collision(human_dist, human_mask, collision_distance: float = 0.55, step_mask=None) -> np.ndarray:
    """H-Coll per episode: 1.0 if any step had a present human closer than ``collision_distance`` m.

    Distances sampled at the steps only; the env also passes its swept-segment
    flag (``robot.human_collisions``) to the accumulator so that a pass-through
    between two steps counts.
    """
    dist = np.asarray(human_dist, dtype=np.float64)
    mask = np.asarray(human_mask, dtype=bool)
    if mask.ndim == dist.ndim - 1:
        mask = mask[..., None, :]
    hit = np.any((dist < collision_distance) & mask, axis=-1)
    if step_mask is not None:
        hit &= np.asarray(step_mask, dtype=bool)
    return np.any(hit, axis=-1).astype(np.float64)


class EpisodeMetricsAccumulator:
    """Running per-episode sums for B sub-environments, updated once per step with arrays.

    Call :meth:`reset` for the sub-environments that start an episode, :meth:`update`
    after every step of all B, and :meth:`values` to read the metrics (running
    values; final for the sub-environments whose episode ended at this step).

    >>> import numpy as np
    >>> acc = EpisodeMetricsAccumulator(1)
    >>> acc.reset(np.array([True]), start_xy=np.zeros((1, 2)), shortest_path=np.array([0.5]))
    >>> for x in (0.25, 0.5, 0.5):
    ...     acc.update(np.array([[x, 0.0]]), np.full((1, 1), 3.0), np.ones((1, 1), bool))
    >>> m = acc.values(success=np.array([True]))
    >>> float(m["spl"][0]), float(m["stl"][0]), int(m["num_steps"][0])
    (1.0, 0.6666666666666666, 3)
    """

    def __init__(self, num_envs: int, cfg: MetricsConfig | None = None):
        self.cfg = cfg or MetricsConfig()
        self.num_envs = int(num_envs)
        b = self.num_envs
        self.last_xy = np.zeros((b, 2))
        self.shortest_path = np.zeros(b)
        self.path_length = np.zeros(b)
        self.num_steps = np.zeros(b, dtype=np.int64)
        self.safe_steps = np.zeros(b, dtype=np.int64)
        self.h_coll = np.zeros(b, dtype=bool)

    def reset(self, env_mask, start_xy, shortest_path) -> None:
        """Start episodes where ``env_mask`` (B,) is True: start positions (B, 2), ℓ* (B,) in m."""
        m = np.asarray(env_mask, dtype=bool)
        self.last_xy[m] = np.asarray(start_xy, dtype=np.float64)[m]
        self.shortest_path[m] = np.asarray(shortest_path, dtype=np.float64)[m]
        self.path_length[m] = 0.0
        self.num_steps[m] = 0
        self.safe_steps[m] = 0
        self.h_coll[m] = False

    def update(self, positions, human_dist, human_mask, collided=None, active=None) -> None:
        """Add one step: robot positions (B, 2) after the step, human centre distances and mask (B, M).

        ``collided`` (B,) is the env's human-collision flag for this step (the swept
        check); ``active`` (B,) False leaves a
        sub-environment's sums untouched.
        """
        pos = np.asarray(positions, dtype=np.float64)
        act = np.ones(self.num_envs, dtype=bool) if active is None else np.asarray(active, dtype=bool)
        dist = np.asarray(human_dist, dtype=np.float64)
        mask = np.asarray(human_mask, dtype=bool)
        moved = np.linalg.norm(pos - self.last_xy, axis=-1)
        self.path_length += np.where(act, moved, 0.0)
        self.last_xy = np.where(act[:, None], pos, self.last_xy)
        self.num_steps += act
        safe = np.all((dist >= self.cfg.personal_space) | ~mask, axis=-1)
        self.safe_steps += act & safe
        touched = np.any((dist < self.cfg.collision_distance) & mask, axis=-1)
        if collided is not None:
            touched |= np.asarray(collided, dtype=bool)
        self.h_coll |= act & touched

    def values(self, success) -> dict[str, np.ndarray]:
        """The metrics of all B episodes so far, given this step's success flags (B,)."""
        s = np.asarray(success, dtype=bool)
        cfg = self.cfg
        return {
            "success": s.astype(np.float64),
            "spl": spl(s, self.shortest_path, self.path_length),
            "stl": stl(s, self.shortest_path, self.num_steps, cfg.robot_speed, cfg.dt),
            "psc": psc(self.safe_steps, self.num_steps),
            "h_coll": self.h_coll.astype(np.float64),
            "path_length": self.path_length.copy(),
            "num_steps": self.num_steps.copy(),
        }

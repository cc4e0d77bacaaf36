"""The A* baseline (SPEC §9): the oracle map, grid A* to the goal, followed with discrete actions.

Blind to humans. Each step, per sub-environment:

1. STOP when the geodesic distance to the goal (privileged) is below the success
   distance, so every STOP it calls succeeds;
2. otherwise head for the next A* waypoint (:mod:`falcon.baselines.planner`):
   turn toward it when the heading is off by more than ``heading_tolerance_deg``,
   else step forward. On the last leg the tolerance shrinks with the distance so
   that the robot arrives within ``goal_lateral_tolerance`` of the goal instead
   of passing it by; after a forward step that made no progress (the robot
   slid along an obstacle) it turns until aligned within half a turn and replans.

>>> from falcon.envs.make_env import make_env          # doctest: +SKIP
>>> env = make_env(EnvConfig(split="test", humans=False)) # doctest: +SKIP
>>> policy = AStarPolicy.from_env(env)                  # doctest: +SKIP
>>> env.rollout(500, policy, break_when_any_done=False)  # doctest: +SKIP
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from falcon.baselines.planner import PlannerConfig, WaypointPlanner
from falcon.baselines.policy import OraclePolicy, OracleWorld, turn_or_forward
from falcon.sim.robot import FORWARD, STOP
from falcon.errors import FalconInputError

# A forward step that moved less than this share of its length counts as stuck.
_STUCK_FRACTION = 0.2


@dataclass(frozen=True)
class AStarConfig:
    """Controller settings of the A* follower (the planner's in ``planner``)."""

    heading_tolerance_deg: float = 15.0  # degrees; turn instead of stepping when the waypoint is farther off
    goal_lateral_tolerance: float = 0.1  # m; on the last leg, the sideways miss at the goal allowed by the heading
    stop_margin: float = 0.0  # m; STOP once the geodesic distance is below the success distance minus this
    planner: PlannerConfig = field(default_factory=PlannerConfig)  # waypoint passing and replanning

    def __post_init__(self) -> None:
        if not (0 < self.heading_tolerance_deg < 90):
            raise FalconInputError(f"must be in (0, 90) degrees, got {self.heading_tolerance_deg!r}",
                                   path="astar config", field="heading_tolerance_deg")
        if not self.goal_lateral_tolerance > 0:
            raise FalconInputError(f"must be > 0 metres, got {self.goal_lateral_tolerance!r}",
                                   path="astar config", field="goal_lateral_tolerance")
        if not (isinstance(self.stop_margin, (int, float)) and np.isfinite(self.stop_margin) and self.stop_margin >= 0):
            raise FalconInputError(f"must be >= 0 metres, got {self.stop_margin!r}", path="astar config",
                                   field="stop_margin")


class WaypointFollower(OraclePolicy):
    """Shared by A* and ORCA: the planner, the STOP rule, the stuck detector and the heading tolerance."""

    def __init__(self, world: OracleWorld, cfg: AStarConfig | None = None):
        super().__init__(world)
        self.cfg = cfg or AStarConfig()
        if self.cfg.stop_margin >= world.success_distance:
            raise FalconInputError(f"must be below the success distance ({world.success_distance} m), got "
                                   f"{self.cfg.stop_margin!r}", path="astar config", field="stop_margin")
        self.planner = WaypointPlanner(world.navgrids, self.cfg.planner)
        self._resize(0)

    def _resize(self, n: int) -> None:
        super()._resize(n)
        self.planner.reset(n=n)
        self.last_xy = np.full((n, 2), np.nan)
        self.last_action = np.full(n, -1, dtype=np.int64)

    def reset(self, rows: np.ndarray | None = None) -> None:
        rows = np.ones(self._num_rows, bool) if rows is None else np.asarray(rows, bool).reshape(self._num_rows)
        self.planner.reset(rows)
        self.last_xy[rows] = np.nan
        self.last_action[rows] = -1

    def _stuck(self, xy: np.ndarray) -> np.ndarray:
        """(B,) True where the previous FORWARD moved less than a fifth of a step."""
        moved = np.linalg.norm(xy - self.last_xy, axis=1)
        return (self.last_action == FORWARD) & (moved < _STUCK_FRACTION * self.world.forward_step)

    def _tolerance(self, xy: np.ndarray, target: np.ndarray, final: np.ndarray, stuck: np.ndarray) -> np.ndarray:
        """(B,) heading tolerance (rad): the configured one, narrower on the last leg and after a slide."""
        base = math.radians(self.cfg.heading_tolerance_deg)
        d = np.linalg.norm(target - xy, axis=1)
        leg = np.arcsin(np.clip(self.cfg.goal_lateral_tolerance / np.maximum(d, 1e-9), 0.0, 1.0))
        tol = np.where(final, np.minimum(base, leg), base)
        return np.where(stuck, 0.0, tol)

    def _remember(self, xy: np.ndarray, action: np.ndarray) -> np.ndarray:
        self.last_xy = xy.copy()
        self.last_action = action.copy()
        return action

    def _stop_rows(self, obs: dict) -> np.ndarray:
        return obs["geodesic"] < self.world.success_distance - self.cfg.stop_margin


class AStarPolicy(WaypointFollower):
    """Grid A* on the eroded map, followed by turn-or-forward; STOP within the success distance."""

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        pose = obs["pose"].astype(np.float64)
        xy = pose[:, :2]
        stuck = self._stuck(xy)
        self.planner.invalidate(stuck)
        target, final = self.planner.next_waypoints(xy, obs["goal"], obs["scene"])
        desired = np.arctan2(target[:, 1] - xy[:, 1], target[:, 0] - xy[:, 0])
        action = turn_or_forward(pose[:, 2], desired, self._tolerance(xy, target, final, stuck), self.turn_angle)
        action = np.where(self._stop_rows(obs), STOP, action)
        return self._remember(xy, action)

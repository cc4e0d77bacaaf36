"""The ORCA baseline (SPEC §9): A* waypoints as preferred velocity, a true ORCA velocity, discrete actions.

Each step, per sub-environment, the robot is one ORCA agent (radius 0.25 m, max
speed 1 m/s) among the humans, whose oracle positions and velocities (world
frame, privileged) make them agents too (preferred velocity = current velocity),
with the scene's obstacle polygons; :func:`falcon.sim.crowd.orca.orca_step` returns
the robot's collision-free velocity ``v`` for all rows in one call. The
preferred velocity points at the next A* waypoint at full speed.

``v`` becomes the discrete action that best realises it: a FORWARD step realises
``speed · heading``, a turn realises standing still. So the robot steps forward
when the forward velocity is nearer to ``v`` than standing still
(``|v| cos(error) > speed / 2``), or when ``v`` points within the heading
tolerance and is at least ``wait_speed_fraction`` of the max speed; otherwise it
turns toward ``v``, or toward the waypoint when ORCA asks it to wait (``|v|``
below that fraction). Humans here do not avoid the robot while ORCA assumes
they take half of each avoidance, so the robot keeps ``safety_margin`` more
distance from them. STOP only at
the goal (geodesic distance below the success distance), as A*.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from falcon import keys
from falcon.baselines.astar import AStarConfig, WaypointFollower
from falcon.baselines.policy import OracleWorld, effective_tolerance, wrap_angle
from falcon.sim.crowd.obstacles import ObstaclePack
from falcon.sim.crowd.orca import OrcaParams, orca_step
from falcon.sim.robot import FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from falcon.errors import FalconInputError


@dataclass(frozen=True)
class OrcaPolicyConfig:
    """The ORCA baseline's robot agent and its follower."""

    robot_radius: float = 0.25  # m, the robot as an ORCA agent (SPEC §1 disc)
    max_speed: float = 1.0  # m/s, the robot's ORCA max speed (forward step / dt)
    human_radius: float | None = None  # m, humans as ORCA agents (None: the env's human radius, 0.3)
    safety_margin: float = 0.25  # m added to the human radius (the humans do not reciprocate)
    wait_speed_fraction: float = 0.3  # below this share of max speed, ORCA's velocity means "wait": turn in place
    # Neighbours and horizons (time_step = env dt). A 4 s agent horizon (RVO2's examples use 2-10 s):
    # turning in place takes 10 degrees a step, so the robot must start giving way early.
    orca: OrcaParams = field(default_factory=lambda: OrcaParams(time_horizon=4.0))
    follower: AStarConfig = field(default_factory=AStarConfig)  # waypoints, heading tolerance, replanning

    def __post_init__(self) -> None:
        for name in ("robot_radius", "max_speed"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0):
                raise FalconInputError(f"must be a positive number, got {value!r}", path="orca baseline config", field=name)
        if not self.safety_margin >= 0:
            raise FalconInputError(f"must be >= 0 metres, got {self.safety_margin!r}", path="orca baseline config",
                                   field="safety_margin")
        if self.human_radius is not None and not self.human_radius > 0:
            raise FalconInputError(f"must be > 0 metres, got {self.human_radius!r}", path="orca baseline config",
                                   field="human_radius")
        if not 0 <= self.wait_speed_fraction < 1:
            raise FalconInputError(f"must be in [0, 1), got {self.wait_speed_fraction!r}", path="orca baseline config",
                                   field="wait_speed_fraction")


class OrcaPolicy(WaypointFollower):
    """ORCA around oracle humans toward the A* waypoints, realised with the discrete actions."""

    extra_keys = {
        "human_pos": keys.HUMAN_POS_WORLD,
        "human_vel": keys.HUMAN_VEL_WORLD,
        "human_mask": keys.HUMAN_MASK,
    }

    def __init__(self, world: OracleWorld, cfg: OrcaPolicyConfig | None = None):
        cfg = cfg or OrcaPolicyConfig()
        super().__init__(world, cfg.follower)
        self.orca_cfg = cfg
        self.human_radius = (cfg.human_radius if cfg.human_radius is not None else world.human_radius) + cfg.safety_margin
        self.params = dataclasses.replace(cfg.orca, time_step=world.dt)
        sets = world.obstacle_sets or []
        self.pack = ObstaclePack.from_sets(sets) if sets else None

    def preferred_velocity(self, xy: np.ndarray, target: np.ndarray) -> np.ndarray:
        """(B, 2) m/s toward ``target`` at max speed.

        No slowing near the goal: the robot moves in whole forward steps anyway,
        and the STOP rule ends the episode once it is within the success distance.
        """
        to = target - xy
        d = np.linalg.norm(to, axis=1, keepdims=True)
        return np.divide(to, d, out=np.zeros_like(to), where=d > 1e-9) * self.orca_cfg.max_speed

    def robot_velocity(self, xy: np.ndarray) -> np.ndarray:
        """(B, 2) m/s: the last step's displacement over dt (0 at an episode start)."""
        if self.last_xy.shape != xy.shape:  # no step seen yet for this batch
            return np.zeros_like(xy)
        v = (xy - self.last_xy) / self.world.dt
        return np.where(np.isfinite(v), v, 0.0)

    def orca_velocity(self, obs: dict, xy: np.ndarray, pref: np.ndarray) -> np.ndarray:
        """(B, 2) the robot's new ORCA velocity among the present humans and the scene's obstacles."""
        mask = obs["human_mask"].astype(bool)
        hpos = obs["human_pos"].astype(np.float64)
        hvel = obs["human_vel"].astype(np.float64)
        n, m = mask.shape
        pos = np.concatenate([xy[:, None], hpos], axis=1)
        vel = np.concatenate([self.robot_velocity(xy)[:, None], hvel], axis=1)
        prefs = np.concatenate([pref[:, None], hvel], axis=1)
        radius = np.concatenate([np.full((n, 1), self.orca_cfg.robot_radius), np.full((n, m), self.human_radius)], axis=1)
        # Humans' own speed limits matter only for their half of the avoidance; their current speed bounds it.
        speed = np.concatenate([np.full((n, 1), self.orca_cfg.max_speed),
                                np.maximum(np.linalg.norm(hvel, axis=-1), 1e-3)], axis=1)
        active = np.concatenate([np.ones((n, 1), bool), mask], axis=1)
        if self.pack is None:
            new = orca_step(pos, vel, prefs, radius, speed, active, None, self.params, parallel=False)
        else:
            new = orca_step(pos, vel, prefs, radius, speed, active, self.pack, self.params,
                            obstacle_index=obs["scene"], parallel=False)
        return new[:, 0]

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        pose = obs["pose"].astype(np.float64)
        xy, yaw = pose[:, :2], pose[:, 2]
        stuck = self._stuck(xy)
        self.planner.invalidate(stuck)
        target, final = self.planner.next_waypoints(xy, obs["goal"], obs["scene"])
        pref = self.preferred_velocity(xy, target)
        v = self.orca_velocity(obs, xy, pref)
        speed = np.linalg.norm(v, axis=1)
        err_v = wrap_angle(np.arctan2(v[:, 1], v[:, 0]) - yaw)
        err_wp = wrap_angle(np.arctan2(target[:, 1] - xy[:, 1], target[:, 0] - xy[:, 0]) - yaw)
        tol = effective_tolerance(self._tolerance(xy, target, final, stuck), self.turn_angle)
        waiting = speed < self.orca_cfg.wait_speed_fraction * self.orca_cfg.max_speed
        # FORWARD realises speed·heading, a turn realises standing still. Step when speed·heading is the
        # nearer of the two to v, or when v points ahead and is not a wait (a slow v still moves the robot
        # its way; rounding it to 0 would deadlock it by obstacles). On the last leg only the heading
        # tolerance counts, else the robot would circle the goal.
        nearer = (speed * np.cos(err_v) > 0.5 * self.world.speed) & ~final
        forward = nearer | (~waiting & (np.abs(err_v) <= tol))
        # Turn toward v; when ORCA says wait, toward the waypoint, to be ready once the way clears.
        turn_err = np.where(waiting, err_wp, err_v)
        action = np.where(forward, FORWARD, np.where(turn_err >= 0, TURN_LEFT, TURN_RIGHT))
        action = np.where(self._stop_rows(obs), STOP, action).astype(np.int64)
        return self._remember(xy, action)

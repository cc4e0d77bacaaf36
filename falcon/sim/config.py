"""Typed configuration of the batched simulator: every default is written here (conf/env/ holds changes).

Every field has its unit in the comment. ``validate()`` raises
:class:`~falcon.errors.FalconInputError` naming the key and the accepted values,
so an impossible config fails at construction, not ten thousand steps later.
The TorchRL layer's :class:`falcon.envs.config.EnvConfig` extends it with the
dataset and the env's own reward.

``action`` picks the robot's controls: ``discrete`` (the paper's STOP / FORWARD /
TURN_LEFT / TURN_RIGHT) or ``velocity``, one ``[v, ω]`` command per step
(m/s, rad/s) clipped to :meth:`SimConfig.velocity_bounds`, as Habitat's velocity
action clips. Under velocity control STOP counts as called at a step whose
commanded ``v < stop_speed`` ends within ``success_distance`` (geodesic) of the
goal: that step succeeds and ends the episode. Slow driving farther out ends
nothing (an episode then ends by success, a human collision or ``max_steps``).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from falcon import keys
from falcon.errors import FalconInputError
from falcon.sim.robot import RobotConfig

log = logging.getLogger(__name__)

EPISODE_ORDERS = ("random", "sequential")
RENDERER_BACKENDS = ("auto", "embree", "gl")
# How the humans perceive the robot: false (they walk through it, as in the paper) | orca (an agent of their ORCA).
HUMANS_SEE_ROBOT = ("false", "orca")
SENSORS = keys.SENSOR_KEYS  # what env.sensors may list: depth (the camera) | lidar (falcon/sim/camera/lidar.py)
ACTIONS = ("discrete", "velocity")  # what env.action may be: the paper's four actions | [v, ω] commands
MIN_LIDAR_BEAMS, MAX_LIDAR_BEAMS = 8, 4096  # beams of a scan: fewer is no scan (the lidar encoder's stride-2 convs need 8)


def invalid(key: str, value: object, accepted: str) -> FalconInputError:
    """The error for an impossible ``env.<key>`` value."""
    return FalconInputError(f"invalid value {value!r}; accepted: {accepted}", path="env config", field=f"env.{key}")


@dataclass
class SimConfig:
    """Batched simulator settings (SPEC §1, §3)."""

    num_envs: int = 16  # B, sub-environments stepped together in one batched env
    resolution: int = 128  # depth image side, pixels (paper 256)
    max_steps: int = 500  # steps before truncation
    dt: float = 0.25  # seconds of simulated time per step
    action: str = "discrete"  # discrete (STOP / FORWARD / TURN_LEFT / TURN_RIGHT, the paper's) | velocity ([v, ω] per step)
    max_linear_speed: float = 1.0  # m/s, action=velocity: v is clipped to [0, this]; STL's robot speed
    max_angular_speed: float | None = None  # rad/s, action=velocity: ω is clipped to [-this, this]; null: the discrete turn rate (10° per dt)
    stop_speed: float = 0.1  # m/s, action=velocity: v below this within success_distance is STOP, in (0, max_linear_speed)
    success_distance: float = 0.2  # metres, geodesic, for success on STOP
    humans: bool = True  # False: no humans (PointNav pretraining)
    max_humans: int = 6  # M, slots for humans in privileged tensors
    future_horizon: int = 5  # H, steps of time-indexed human futures
    end_on_human_collision: bool = True  # terminate the episode when the robot touches a human
    humans_avoid_robot: bool = False  # deprecated (old configs still load): true means humans_see_robot=orca
    humans_see_robot: str = "false"  # false (humans walk through the robot, the paper's) | orca (the robot is an agent in their ORCA, at its current velocity)
    robot_responsibility: float = 0.5  # humans_see_robot=orca: share of avoiding a human takes on against the robot, in (0, 1] (0.5 reciprocal ORCA, 1.0 all)
    distracted_fraction: float = 0.0  # humans_see_robot=orca: share of humans who ignore the robot, in [0, 1] (per episode and human: episodes.human_attention)
    episode_order: str = "random"  # random (training) | sequential (evaluation: each episode once, in order)
    psc_distance: float = 1.0  # metres, PSC counts steps with every human at least this far
    renderer_threads: int | None = None  # ray-casting threads (None: all cores; collection workers: their share)
    render_terminal: bool = False  # render the last frame of terminated episodes too (no policy or value reads it)
    renderer_backend: str = "auto"  # depth renderer: auto (gl if an EGL context opens, else embree) | embree (pip-only ray casting) | gl (moderngl + EGL, faster)

    episode_cache_mib: float = 1024.0  # MiB for the episodes' goal fields, computed once at start when all fit (else an LRU)
    sensors: list = field(default_factory=lambda: [keys.DEPTH])  # observations the policy gets: [depth] | [lidar] | [depth, lidar]
    lidar_beams: int = 360  # planar lidar beams, evenly over 360°, beam 0 straight ahead, counter-clockwise (sensors with lidar)
    lidar_range: float = 10.0  # metres; lidar readings are clipped here and divided by it (misses read 1.0), as depth
    lidar_height: float = 0.2  # metres above the floor: under the lowest furniture top (0.25 m) and through human legs
    lidar_noise_std: float = 0.0  # metres, std of Gaussian noise on each lidar return (0: exact), seeded with the env

    def validate(self) -> SimConfig:
        bad = invalid
        if self.episode_order not in EPISODE_ORDERS:
            raise bad("episode_order", self.episode_order, " | ".join(EPISODE_ORDERS))
        if self.renderer_backend not in RENDERER_BACKENDS:
            raise bad("renderer_backend", self.renderer_backend, " | ".join(RENDERER_BACKENDS))
        if self.renderer_backend == "gl":  # fail here, not in a collection worker: probed once per process
            from falcon.sim.camera.depth_gl import GL_NEEDS, gl_probe

            usable, why = gl_probe()
            if not usable:
                raise bad("renderer_backend", "gl", f"auto (gl where it runs, else embree) | embree | gl once "
                          f"{GL_NEEDS} are installed; gl cannot run here: {why}")
        if not isinstance(self.num_envs, int) or self.num_envs < 1:
            raise bad("num_envs", self.num_envs, "an integer >= 1")
        if not isinstance(self.resolution, int) or not 8 <= self.resolution <= 1024:
            raise bad("resolution", self.resolution, "an integer in [8, 1024]")
        if not isinstance(self.max_steps, int) or self.max_steps < 1:
            raise bad("max_steps", self.max_steps, "an integer >= 1")
        if not self.dt > 0:
            raise bad("dt", self.dt, "seconds > 0")
        if not self.success_distance > 0:
            raise bad("success_distance", self.success_distance, "metres > 0")
        if not isinstance(self.max_humans, int) or not 0 <= self.max_humans <= 32:
            raise bad("max_humans", self.max_humans, "an integer in [0, 32]")
        if not isinstance(self.future_horizon, int) or self.future_horizon < 1:
            raise bad("future_horizon", self.future_horizon, "an integer >= 1")
        if not self.psc_distance > 0:
            raise bad("psc_distance", self.psc_distance, "metres > 0")
        self._validate_action()
        self._validate_sensors()
        self._validate_robot_sight()
        if isinstance(self.episode_cache_mib, bool) or not (isinstance(self.episode_cache_mib, (int, float))
                                                              and self.episode_cache_mib >= 0):
            raise bad("episode_cache_mib", self.episode_cache_mib, "MiB >= 0")
        return self

    def velocity_bounds(self, robot: RobotConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)``, each (2,) float64: the bounds of a velocity command ``[v m/s, ω rad/s]``.

        ``low = [0, -ω_max]``, ``high = [max_linear_speed, ω_max]``, with ``ω_max``
        ``max_angular_speed`` or, where that is None, the discrete turn rate
        ``robot.turn_rate`` (``RobotConfig(dt=self.dt)`` when ``robot`` is None).
        """
        w = (robot or RobotConfig(dt=self.dt)).turn_rate if self.max_angular_speed is None else self.max_angular_speed
        return np.array([0.0, -float(w)]), np.array([float(self.max_linear_speed), float(w)])

    def _validate_action(self) -> None:
        """env.action and the velocity keys (checked whichever the action, as the lidar keys are)."""
        bad = invalid
        if self.action not in ACTIONS:
            raise bad("action", self.action, " | ".join(ACTIONS))
        v = self.max_linear_speed
        if not (_is_number(v) and v > 0):
            raise bad("max_linear_speed", v, "finite m/s > 0")
        w = self.max_angular_speed
        if w is not None and not (_is_number(w) and w > 0):
            raise bad("max_angular_speed", w, "finite rad/s > 0, or null (the discrete turn rate)")
        stop = self.stop_speed
        if not (_is_number(stop) and 0 < stop < v):
            raise bad("stop_speed", stop, f"m/s in (0, max_linear_speed = {v})")

    @property
    def robot_sight(self) -> str:
        """The effective ``humans_see_robot``: ``"false"`` | ``"orca"`` (the deprecated ``humans_avoid_robot=true`` is orca)."""
        if self.humans_avoid_robot is True:
            return "orca"
        return _see_robot_value(self.humans_see_robot) or "false"

    def _validate_robot_sight(self) -> None:
        """humans_see_robot, its two numbers and the deprecated humans_avoid_robot."""
        bad = invalid
        if _see_robot_value(self.humans_see_robot) is None:
            raise bad("humans_see_robot", self.humans_see_robot, " | ".join(HUMANS_SEE_ROBOT))
        if not isinstance(self.humans_avoid_robot, bool):
            raise bad("humans_avoid_robot", self.humans_avoid_robot, "true | false (deprecated: use humans_see_robot)")
        if self.humans_avoid_robot:
            log.warning("env.humans_avoid_robot is deprecated: it means env.humans_see_robot=orca; set that instead")
        share = self.robot_responsibility
        if not (_is_number(share) and 0.0 < share <= 1.0):
            raise bad("robot_responsibility", share, "a number in (0, 1]: the share of avoiding the humans take on "
                                                     "(0.5 reciprocal ORCA, 1.0 all of it)")
        frac = self.distracted_fraction
        if not (_is_number(frac) and 0.0 <= frac <= 1.0):
            raise bad("distracted_fraction", frac, "a number in [0, 1]: the share of humans who ignore the robot")

    def _validate_sensors(self) -> None:
        """env.sensors and the lidar keys: one error naming the key (lidar keys are checked even when unused)."""
        bad = invalid
        sensors = self.sensors
        names = list(sensors) if isinstance(sensors, (list, tuple)) else None
        if (names is None or not names or not all(isinstance(s, str) and s in SENSORS for s in names)
                or len(set(names)) != len(names)):
            raise bad("sensors", names if names is not None else sensors,
                      f"a non-empty list of distinct names from {list(SENSORS)}, e.g. [lidar] or [depth, lidar]")
        beams = self.lidar_beams
        if isinstance(beams, bool) or not isinstance(beams, int) or not MIN_LIDAR_BEAMS <= beams <= MAX_LIDAR_BEAMS:
            raise bad("lidar_beams", beams, f"an integer in [{MIN_LIDAR_BEAMS}, {MAX_LIDAR_BEAMS}]")
        for key, low_open in (("lidar_range", True), ("lidar_height", True), ("lidar_noise_std", False)):
            value = getattr(self, key)
            number = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
            if not number or value < 0 or (low_open and value == 0):
                raise bad(key, value, "finite metres " + ("> 0" if low_open else ">= 0"))


def _see_robot_value(value) -> str | None:
    """``humans_see_robot`` as one of :data:`HUMANS_SEE_ROBOT`, or None; YAML's ``false`` arrives as False or "False"."""
    if value is False or (isinstance(value, str) and value.lower() == "false"):
        return "false"
    return value if isinstance(value, str) and value in HUMANS_SEE_ROBOT else None


def _is_number(value) -> bool:
    """A finite int or float (not a bool)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)

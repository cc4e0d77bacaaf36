"""The batched SocialNav simulator: B robots, each in its own scene and episode, arrays only.

One :class:`SocialNavSimulator` steps every sub-environment at once: robot motion
on the navigation grids, the ORCA crowd, swept human-collision checks, geodesic
progress, termination, SPEC §8 metrics and the sensors ``env.sensors`` names (the
depth camera, the planar lidar). ``env.action`` picks the controls: discrete
actions (B,) or velocity commands (B, 2) ``[v, ω]``, clipped to
:meth:`SimConfig.velocity_bounds` (the STOP rule of velocity control is in
:mod:`falcon.sim.config`). It knows nothing of torch;
:class:`falcon.envs.socialnav_env.SocialNavEnv` wraps it for TorchRL and
:mod:`falcon.envs.gym_env` for gymnasium.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from falcon import keys
from falcon.sim.crowd.crowd import Crowd, CrowdConfig
from falcon.sim.camera.depth import DepthRenderer
from falcon.sim.camera.lidar import LidarScanner
from falcon.sim.metrics import EpisodeMetricsAccumulator, MetricsConfig
from falcon.sim.robot import STOP, RobotConfig, RobotMotion, human_collisions
from falcon.errors import FalconInputError
from falcon.sim.config import SENSORS, SimConfig
from falcon.sim.episode_cache import EpisodeCache
from falcon.sim.episodes.episodes import human_attention
from falcon.sim.jit_cache import announce_kernel_compilation

log = logging.getLogger(__name__)

_LIDAR_NOISE_STREAM = 1  # the lidar noise's own stream of the seed: noise on or off, a seed draws the same episodes


@dataclass
class SimWorld:
    """The static part of a batch: scenes with their grids, obstacles and the episodes on them."""

    scene_ids: list  # str, the episodes' scene_id of each scene, index = scene_index
    scenes: list  # falcon.sim.scenes.scene.Scene, index = scene_index
    navgrids: list  # falcon.sim.navigation.navgrid.NavGrid per scene
    obstacle_sets: list  # falcon.sim.crowd.obstacles.ObstacleSet per scene (ORCA obstacles)
    episodes: list  # falcon.sim.episodes.episodes.Episode
    episode_scene: np.ndarray  # (n_episodes,) int64 scene index of each episode

    @classmethod
    def build(cls, scene_ids: Sequence[str], scenes: Sequence, navgrids: Sequence, obstacle_sets: Sequence,
              episodes: Sequence) -> SimWorld:
        if not episodes:
            raise FalconInputError("no episodes: the split is empty", field="episodes")
        by_id = {sid: k for k, sid in enumerate(scene_ids)}
        missing = sorted({e.scene_id for e in episodes} - set(by_id))
        if missing:
            raise FalconInputError(
                f"episodes name scenes that were not loaded: {missing[:5]}; loaded: {sorted(by_id)[:10]}",
                field="scene_id",
            )
        episode_scene = np.array([by_id[e.scene_id] for e in episodes], dtype=np.int64)
        return cls(list(scene_ids), list(scenes), list(navgrids), list(obstacle_sets), list(episodes), episode_scene)


class SocialNavSimulator:
    """B sub-environments over a :class:`SimWorld`, stepped with arrays."""

    def __init__(self, world: SimWorld, cfg: SimConfig, robot: RobotConfig | None = None,
                 crowd: CrowdConfig | None = None, seed: int = 0):
        self.cfg = cfg.validate()
        self.world = world
        self.robot_cfg = robot or RobotConfig(dt=cfg.dt)
        if abs(self.robot_cfg.dt - cfg.dt) > 1e-12:
            raise FalconInputError(f"robot dt {self.robot_cfg.dt} s differs from env dt {cfg.dt} s", field="env.dt")
        b, m = cfg.num_envs, cfg.max_humans
        self.num_envs, self.max_humans, self.horizon = b, m, cfg.future_horizon
        self.rng = np.random.default_rng(seed)
        self.lidar_rng = np.random.default_rng((seed, _LIDAR_NOISE_STREAM))
        announce_kernel_compilation()  # a cold numba cache's compile (here and at the first step) says so
        self.motion = RobotMotion(world.navgrids, self.robot_cfg)
        self.velocity_control = cfg.action == "velocity"
        self.velocity_low, self.velocity_high = cfg.velocity_bounds(self.robot_cfg)
        self._robot_seen = cfg.robot_sight == "orca"  # env.humans_see_robot: the robot is an agent of the humans' ORCA
        self.crowd = Crowd(b, m, crowd or CrowdConfig(dt=cfg.dt, avoid_robot=self._robot_seen,
                                                      robot_radius=self.robot_cfg.radius,
                                                      robot_responsibility=cfg.robot_responsibility))
        meshes = [s.mesh for s in world.scenes]
        self.sensors = tuple(k for k in SENSORS if k in cfg.sensors)  # env.sensors in the one order of keys.SENSOR_KEYS
        self.renderer = DepthRenderer(meshes, resolution=cfg.resolution, num_threads=cfg.renderer_threads,
                                      backend=cfg.renderer_backend) if keys.DEPTH in self.sensors else None
        self.lidar = LidarScanner(meshes, beams=cfg.lidar_beams, max_range=cfg.lidar_range, height=cfg.lidar_height,
                                  noise_std=cfg.lidar_noise_std, num_threads=cfg.renderer_threads,
                                  share=self.renderer) if keys.LIDAR in self.sensors else None
        self.metrics = EpisodeMetricsAccumulator(b, MetricsConfig(
            success_distance=cfg.success_distance, personal_space=cfg.psc_distance,
            collision_distance=self.robot_cfg.radius + self.crowd.cfg.human_radius,
            robot_speed=cfg.max_linear_speed if self.velocity_control else self.robot_cfg.speed, dt=cfg.dt))
        self._floor_z = np.array([g.floor_z for g in world.navgrids])
        self.episode_cache = EpisodeCache(world, b, cfg.episode_cache_mib)
        self.episode_cache.prepare(self.crowd, cfg.humans, m)
        self._env_row = np.full(b, -1, dtype=np.int64)  # pool row of each sub-environment's episode
        self._next_episode = 0
        # per-sub-environment state
        self.episode_index = np.zeros(b, dtype=np.int64)
        self.scene_index = np.zeros(b, dtype=np.int64)
        self.pose = np.zeros((b, 3))
        self.goal = np.zeros((b, 2))
        self.steps = np.zeros(b, dtype=np.int64)
        # discrete: (B,) int, previous action + 1 (0 at a start); velocity: (B, 2) the previous clipped command (0 at a start)
        self.prev_action = np.zeros((b, 2)) if self.velocity_control else np.zeros(b, dtype=np.int64)
        self.geodesic = np.zeros(b)
        self.geodesic_delta = np.zeros(b)
        self.static_collision = np.zeros(b, dtype=bool)
        self.human_collision = np.zeros(b, dtype=bool)
        self.success = np.zeros(b, dtype=bool)
        self.terminated = np.zeros(b, dtype=bool)
        self.truncated = np.zeros(b, dtype=bool)
        self.depth = np.ones((b, cfg.resolution, cfg.resolution), np.float32) if self.renderer is not None else None
        self.lidar_scan = np.ones((b, cfg.lidar_beams), np.float32) if self.lidar is not None else None
        self._every = np.arange(b)

    # --- episodes ------------------------------------------------------------------
    def seed(self, seed: int) -> None:
        """Reseed the episode sampler and the crowd's randomness; restart sequential order."""
        self.rng = np.random.default_rng(seed)
        self.lidar_rng = np.random.default_rng((seed, _LIDAR_NOISE_STREAM))
        self._next_episode = 0

    def _pick_episodes(self, n: int) -> np.ndarray:
        total = len(self.world.episodes)
        if self.cfg.episode_order == "sequential":
            idx = (self._next_episode + np.arange(n)) % total
            self._next_episode += n
            return idx
        return self.rng.integers(0, total, size=n)

    def _geodesic_now(self, envs: np.ndarray) -> np.ndarray:
        """(len(envs),) geodesic distance (m) of each robot to its goal; inf off the grid."""
        return self.episode_cache.geodesic(self._env_row[envs], self.scene_index[envs], self.pose[envs, :2])

    # --- reset / step ----------------------------------------------------------------
    def reset(self, mask: np.ndarray | None = None) -> None:
        """Start new episodes in the sub-environments where ``mask`` (B,) is True (all if None)."""
        mask = np.ones(self.num_envs, bool) if mask is None else np.asarray(mask, bool).reshape(self.num_envs)
        envs = np.flatnonzero(mask)
        if len(envs) == 0:
            return
        picked = self._pick_episodes(len(envs))
        eps = [self.world.episodes[k] for k in picked]
        self.episode_index[envs] = picked
        self.scene_index[envs] = self.world.episode_scene[picked]
        self.pose[envs, :2] = [e.start for e in eps]
        self.pose[envs, 2] = [e.start_yaw for e in eps]
        self.goal[envs] = [e.goal for e in eps]
        self.steps[envs] = 0
        self.prev_action[envs] = 0
        self.static_collision[envs] = False
        self.human_collision[envs] = False
        self.success[envs] = False
        self.terminated[envs] = False
        self.truncated[envs] = False
        self.geodesic_delta[envs] = 0.0
        for i, episode in zip(envs.tolist(), picked.tolist()):
            self._env_row[i] = self.episode_cache.row(episode, self._env_row)
        self.geodesic[envs] = self._geodesic_now(envs)
        if self.cfg.humans:
            waypoints = [e.human_waypoints[: self.max_humans] for e in eps]
            speeds = [e.human_speeds[: self.max_humans] for e in eps]
        else:
            waypoints = [np.zeros((0, 3, 2)) for _ in eps]
            speeds = [np.zeros(0) for _ in eps]
        grids = [self.world.navgrids[s] for s in self.scene_index[envs]]
        obstacles = [self.world.obstacle_sets[s] for s in self.scene_index[envs]]
        distracted = None  # env.distracted_fraction: humans whose attention (episode file or derived) is below it
        if self._robot_seen and self.cfg.distracted_fraction > 0:
            distracted = [human_attention(e)[: len(w)] < self.cfg.distracted_fraction for e, w in zip(eps, waypoints)]
        self.crowd.reset(envs, grids, obstacles, waypoints, speeds, self.rng, distracted)
        # ℓ* is the geodesic start distance on this simulator's own grid.
        self.metrics.reset(mask, self.pose[:, :2], self.geodesic)
        self._render(envs)

    def step(self, actions: np.ndarray) -> None:
        """Advance every sub-environment by one action: (B,) in 0..3, or (B, 2) ``[v, ω]`` under velocity control."""
        p0 = self.pose[:, :2].copy()
        if self.velocity_control:
            command = self._velocity_command(actions)
            self.pose, self.static_collision = self.motion.step_velocity(self.pose, command, self.scene_index)
            stop = command[:, 0] < self.cfg.stop_speed
        else:
            actions = np.asarray(actions).astype(np.int64).reshape(self.num_envs)
            self.pose, self.static_collision = self.motion.step(self.pose, actions, self.scene_index)
            stop = actions == STOP
        q0 = self.crowd.positions.copy()
        self.crowd.step(self.cfg.dt, robot_pos=self.pose[:, :2] if self._robot_seen else None)
        hits = human_collisions(p0, self.pose[:, :2], q0, self.crowd.positions, self.crowd.mask,
                                robot_radius=self.robot_cfg.radius, human_radius=self.crowd.cfg.human_radius)
        self.human_collision = hits.any(axis=-1)
        every = self._every
        new_geo = self._geodesic_now(every)
        self.geodesic_delta = new_geo - self.geodesic
        self.geodesic = new_geo
        self.steps += 1
        self.success = stop & (self.geodesic < self.cfg.success_distance)
        if self.velocity_control:
            self.prev_action = command
            ended = self.success  # a slow step outside the success radius is driving, not STOP
        else:
            self.prev_action = actions + 1
            ended = stop
        self.terminated = ended | (self.human_collision & self.cfg.end_on_human_collision)
        self.truncated = (self.steps >= self.cfg.max_steps) & ~self.terminated
        self.metrics.update(self.pose[:, :2], self.human_distances(), self.crowd.mask,
                            collided=self.human_collision)
        if self.cfg.render_terminal or not self.terminated.any():
            self._render(every)
        else:  # a terminated episode's last frame is never read (no policy step, no bootstrap): skip it
            self._render(np.flatnonzero(~self.terminated))

    def _velocity_command(self, actions) -> np.ndarray:
        """(B, 2) ``[v, ω]`` clipped to the bounds; a wrong shape or a non-finite value is an error."""
        command = np.asarray(actions, dtype=np.float64)
        if command.shape != (self.num_envs, 2):
            raise FalconInputError(f"velocity actions must be shaped ({self.num_envs}, 2) [v, ω], got {command.shape}",
                                   path="SocialNavSimulator.step", field="action")
        if not np.isfinite(command).all():
            bad = command[~np.isfinite(command).all(axis=1)].tolist()
            raise FalconInputError(f"velocity actions must be finite, got {bad}; accepted: [v, ω] within low "
                                   f"{self.velocity_low.tolist()}, high {self.velocity_high.tolist()} (clipped there)",
                                   path="SocialNavSimulator.step", field="action")
        return np.clip(command, self.velocity_low, self.velocity_high)

    def _render(self, envs: np.ndarray) -> None:
        if len(envs) == 0:
            return
        if self.lidar is not None:
            self._scan(envs)
        if self.renderer is None:
            return
        if len(envs) == self.num_envs:
            self.renderer.render(self.scene_index, self.pose, self._floor_z[self.scene_index],
                                 self.crowd.positions, self.crowd.mask, out=self.depth)
        else:
            self.depth[envs] = self.renderer.render(self.scene_index[envs], self.pose[envs],
                                                    self._floor_z[self.scene_index[envs]],
                                                    self.crowd.positions[envs], self.crowd.mask[envs])

    def _scan(self, envs: np.ndarray) -> None:
        if len(envs) == self.num_envs:
            self.lidar.scan(self.scene_index, self.pose, self._floor_z[self.scene_index], self.crowd.positions,
                            self.crowd.mask, rng=self.lidar_rng, out=self.lidar_scan)
        else:
            self.lidar_scan[envs] = self.lidar.scan(self.scene_index[envs], self.pose[envs],
                                                    self._floor_z[self.scene_index[envs]], self.crowd.positions[envs],
                                                    self.crowd.mask[envs], rng=self.lidar_rng)

    def close(self) -> None:
        """Stop the sensors' worker threads (and free a GL context); idempotent."""
        if self.lidar is not None:
            self.lidar.close()
        if self.renderer is not None:
            self.renderer.close()

    # --- views -----------------------------------------------------------------------
    @property
    def done(self) -> np.ndarray:
        return self.terminated | self.truncated

    def to_robot_frame(self, xy: np.ndarray) -> np.ndarray:
        """World points (B, ..., 2) into each robot's frame (x forward, y left)."""
        c, s = np.cos(self.pose[:, 2]), np.sin(self.pose[:, 2])
        shape = (self.num_envs,) + (1,) * (xy.ndim - 2)
        rel = xy - self.pose[:, :2].reshape(shape + (2,))
        c, s = c.reshape(shape), s.reshape(shape)
        return np.stack([c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1]], axis=-1)

    def human_distances(self) -> np.ndarray:
        """(B, M) centre distances robot-human (metres); +inf for absent humans."""
        d = np.linalg.norm(self.crowd.positions - self.pose[:, None, :2], axis=-1)
        return np.where(self.crowd.mask, d, np.inf)

    def pointgoal(self) -> np.ndarray:
        """(B, 3) [d, cos θ, sin θ] of the goal in the robot frame."""
        rel = self.to_robot_frame(self.goal)
        d = np.linalg.norm(rel, axis=-1)
        theta = np.arctan2(rel[:, 1], rel[:, 0])
        return np.stack([d, np.cos(theta), np.sin(theta)], axis=-1)

    def human_futures_robot_frame(self) -> np.ndarray:
        """(B, M, H, 2) time-indexed futures in the robot frame; 0 where absent."""
        fut = self.to_robot_frame(self.crowd.futures(self.horizon, self.cfg.dt))
        return np.where(self.crowd.mask[:, :, None, None], fut, 0.0)

    def episode_metrics(self) -> dict[str, np.ndarray]:
        values = self.metrics.values(self.success)
        values["episode_index"] = self.episode_index.copy()
        return values

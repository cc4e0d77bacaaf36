"""A single-environment gymnasium view of the simulator, for users outside TorchRL.

``gymnasium.make("falcon/SocialNav-v0", **EnvConfig fields)`` (after
``import falcon``, or ``gymnasium.make("falcon:falcon/SocialNav-v0", ...)``
without it) gives a ``Dict`` observation of the policy inputs only: the
sensors ``sensors=`` names (``["depth"]`` by default, ``["lidar"]`` or
``["depth", "lidar"]``) with ``pointgoal`` and ``prev_action``; privileged
state (humans, futures, collisions, geodesic distance) is in
``info["privileged"]`` and the SPEC §8
metrics in ``info["episode_metrics"]`` when an episode ends. ``action=`` sets
the action space: ``"discrete"`` (default) ``Discrete(4)``, ``prev_action``
``Discrete(5)``; ``"velocity"`` a ``Box(low, high, (2,), float32)`` of ``[v, ω]``
(:meth:`~falcon.sim.config.SimConfig.velocity_bounds`), ``prev_action`` the same
Box (the previous command). ``step()`` refuses an action outside the space. The reward is the
SPEC §4 PointNav reward (``env.pointnav_*`` weights); the social terms are
TorchRL transforms (:mod:`falcon.envs.transforms`).
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from falcon import keys
from falcon.envs.config import EnvConfig
from falcon.envs.transforms.pointnav import env_pointnav_reward
from falcon.gym_registration import ENV_ID
from falcon.sim.robot import NUM_ACTIONS
from falcon.sim.simulator import SimWorld, SocialNavSimulator
from falcon.errors import FalconInputError

__all__ = ["ENV_ID", "SocialNavGymEnv"]


class SocialNavGymEnv(gym.Env):
    """One SocialNav sub-environment behind the gymnasium API."""

    metadata = {"render_modes": []}

    def __init__(self, world: SimWorld | None = None, **config):
        from falcon.envs.make_env import make_world

        names = {f.name for f in dataclasses.fields(EnvConfig)}
        unknown = sorted(set(config) - names)
        if unknown:
            raise FalconInputError(f"unknown option(s) {unknown}; accepted: {sorted(names)}", path=ENV_ID)
        config.setdefault("num_envs", 1)
        if config["num_envs"] != 1:
            raise FalconInputError("the gymnasium env holds one sub-environment; use SocialNavEnv for batches",
                                   path=ENV_ID, field="num_envs")
        cfg = EnvConfig(**config).validate()
        self.sim = SocialNavSimulator(world or make_world(cfg), cfg)
        r = cfg.resolution
        # No goal is farther than the diagonal of the largest navigation grid (metres).
        far = max(float(np.hypot(*g.navigable.shape)) * g.cell for g in self.sim.world.navgrids)
        sensors = {}
        if self.sim.renderer is not None:
            sensors[keys.DEPTH] = spaces.Box(0.0, 1.0, (1, r, r), np.float32)
        if self.sim.lidar is not None:
            sensors[keys.LIDAR] = spaces.Box(0.0, 1.0, (1, self.sim.lidar.beams), np.float32)
        self.observation_space = spaces.Dict({
            **sensors,
            "pointgoal": spaces.Box(np.array([0.0, -1.0, -1.0], np.float32), np.array([far, 1.0, 1.0], np.float32)),
            "prev_action": self._action_space(prev=True),
        })
        self.action_space = self._action_space(prev=False)

    def _action_space(self, prev: bool) -> spaces.Space:
        """``Discrete`` (``prev``: with 0 for an episode start) or the velocity ``Box`` of ``[v, ω]``."""
        if self.sim.velocity_control:
            low, high = (x.astype(np.float32) for x in (self.sim.velocity_low, self.sim.velocity_high))
            return spaces.Box(low, high, (2,), np.float32)
        return spaces.Discrete(NUM_ACTIONS + 1 if prev else NUM_ACTIONS)

    def _obs(self) -> dict:
        sensors = {}
        if self.sim.depth is not None:
            sensors[keys.DEPTH] = self.sim.depth[:1].copy()
        if self.sim.lidar_scan is not None:
            sensors[keys.LIDAR] = self.sim.lidar_scan[:1].copy()
        return {
            **sensors,
            "pointgoal": self.sim.pointgoal()[0].astype(np.float32),
            "prev_action": (self.sim.prev_action[0].astype(np.float32) if self.sim.velocity_control
                            else int(self.sim.prev_action[0])),
        }

    def _info(self) -> dict:
        sim = self.sim
        mask = sim.crowd.mask[0].copy()
        info = {"privileged": {
            "human_pos": np.where(mask[:, None], sim.to_robot_frame(sim.crowd.positions)[0], 0.0),
            "human_pos_world": np.where(mask[:, None], sim.crowd.positions[0], 0.0),
            "human_vel_world": np.where(mask[:, None], sim.crowd.velocities[0], 0.0),
            "human_mask": mask,
            "human_count": int(mask.sum()),
            "human_future": sim.human_futures_robot_frame()[0],
            "human_dist": sim.human_distances()[0],
            "robot_pose": sim.pose[0].copy(),
            "goal_world": sim.goal[0].copy(),
            "geodesic_to_goal": float(sim.geodesic[0]),
            "dist_to_goal": float(np.linalg.norm(sim.goal[0] - sim.pose[0, :2])),
            "static_collision": bool(sim.static_collision[0]),
            "human_collision": bool(sim.human_collision[0]),
            "success": bool(sim.success[0]),
            "scene_index": int(sim.scene_index[0]),
            "episode_id": sim.world.episodes[sim.episode_index[0]].episode_id,
        }}
        if sim.done[0]:
            info["episode_metrics"] = {k: float(v[0]) for k, v in sim.episode_metrics().items()}
        return info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._check_open("reset")
        super().reset(seed=seed)
        if seed is not None:
            self.sim.seed(seed)
        self.sim.reset()
        return self._obs(), self._info()

    def step(self, action):
        self._check_open("step")
        sim = self.sim
        sim.step(self._checked_action(action))
        reward = float(env_pointnav_reward(sim)[0])
        return self._obs(), reward, bool(sim.terminated[0]), bool(sim.truncated[0]), self._info()

    def _checked_action(self, action) -> np.ndarray:
        """The simulator's (1,) or (1, 2) action; FalconInputError (field ``action``) for one outside the space."""
        if not self.sim.velocity_control:
            if not self.action_space.contains(int(action)):
                raise FalconInputError(f"action {action!r} outside 0..{NUM_ACTIONS - 1}", path=ENV_ID, field="action")
            return np.array([int(action)])
        box = self.action_space
        try:
            value = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            value = np.full(0, np.nan)
        # Not Box.contains: it refuses a float64 array even inside the bounds.
        if value.shape != (2,) or not np.isfinite(value).all() or np.any(value < box.low) or np.any(value > box.high):
            raise FalconInputError(f"action {np.asarray(action).tolist()!r} outside the velocity Box: [v, ω] shaped (2,), "
                                   f"finite, within low {box.low.tolist()} and high {box.high.tolist()}",
                                   path=ENV_ID, field="action")
        return value[None]

    def close(self) -> None:
        """Stop the sensors' worker threads (and free a GL context); the env cannot step after this."""
        self._closed = True
        self.sim.close()
        super().close()

    def _check_open(self, call: str) -> None:
        if getattr(self, "_closed", False):
            raise RuntimeError(f"{ENV_ID}: {call}() after close(): create a new env")

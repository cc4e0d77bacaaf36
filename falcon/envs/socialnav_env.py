"""SocialNavEnv: the batched TorchRL environment over :class:`SocialNavSimulator`.

One ``EnvBase`` with ``batch_size=(B,)`` holds B sub-environments, stepped with
arrays; partial resets follow the ``"_reset"`` mask. Observations are the policy
inputs: the sensors ``env.sensors`` names (``depth`` by default, ``lidar``, or
both) with ``pointgoal`` and ``prev_action``. ``env.action`` sets the action:
``discrete`` a ``Categorical(4)`` (B,) int64, ``velocity`` a ``Bounded`` (B, 2)
float32 ``[v, ω]`` within :meth:`~falcon.sim.config.SimConfig.velocity_bounds`
(``prev_action`` the same spec, the previous clipped command). Everything else the reward
terms, auxiliary targets and oracle baselines need sits under ``"privileged"``,
and SPEC §8 metrics under ``"episode_metrics"`` (final where ``done``).

>>> from falcon.envs.make_env import make_env          # doctest: +SKIP
>>> env = make_env(EnvConfig(num_envs=4, resolution=64)) # doctest: +SKIP
>>> env.rollout(10)["next", "depth"].shape               # doctest: +SKIP
torch.Size([4, 10, 1, 64, 64])
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from falcon import keys
from falcon.sim.metrics import METRICS
from falcon.envs.transforms.pointnav import env_pointnav_reward
from falcon.sim.robot import NUM_ACTIONS
from falcon.sim.simulator import SocialNavSimulator


def _f32(a: np.ndarray) -> torch.Tensor:
    """A float32 tensor of its own (``np.array`` copies, so later simulator updates do not show through)."""
    return torch.from_numpy(np.array(a, dtype=np.float32))


class SocialNavEnv(EnvBase):
    """Batched SocialNav (SPEC §1): sensors + point goal in, discrete actions or velocity commands out."""

    def __init__(self, simulator: SocialNavSimulator, device: str | torch.device = "cpu"):
        super().__init__(device=device, batch_size=torch.Size([simulator.num_envs]))
        self.sim = simulator
        self.pointnav_reward = simulator.cfg.env_reward == "pointnav"
        self._make_specs()

    # --- specs -----------------------------------------------------------------------
    def _make_specs(self) -> None:
        b, m, h, r = self.sim.num_envs, self.sim.max_humans, self.sim.horizon, self.sim.cfg.resolution
        B = (b,)
        f32, i64 = torch.float32, torch.int64

        def flag(*shape):
            return Categorical(2, shape=B + shape, dtype=torch.bool)

        privileged = Composite(
            human_pos=Unbounded(B + (m, 2), dtype=f32),
            human_vel=Unbounded(B + (m, 2), dtype=f32),
            human_future=Unbounded(B + (m, h, 2), dtype=f32),
            human_mask=flag(m),
            human_count=Bounded(0, m, B + (1,), dtype=i64),
            human_dist=Unbounded(B + (m,), dtype=f32),
            human_pos_world=Unbounded(B + (m, 2), dtype=f32),
            human_vel_world=Unbounded(B + (m, 2), dtype=f32),
            geodesic_to_goal=Unbounded(B + (1,), dtype=f32),
            geodesic_delta=Unbounded(B + (1,), dtype=f32),
            dist_to_goal=Unbounded(B + (1,), dtype=f32),
            static_collision=flag(1),
            human_collision=flag(1),
            success=flag(1),
            robot_pose=Unbounded(B + (3,), dtype=f32),
            goal_world=Unbounded(B + (2,), dtype=f32),
            scene_index=Unbounded(B + (1,), dtype=i64),
            episode_index=Unbounded(B + (1,), dtype=i64),
            shape=B,
        )
        metrics = Composite({name: Unbounded(B + (1,), dtype=f32) for name in METRICS}, shape=B)
        metrics["episode_index"] = Unbounded(B + (1,), dtype=i64)
        sensors = {}
        if self.sim.renderer is not None:
            # Values lie in [0, 1]; Unbounded because TorchRL clones the output spec ~250 times while
            # building a transformed env, and a Bounded spec's full-size low/high made that peak at 2.8 GiB (256², B=16).
            sensors[keys.DEPTH] = Unbounded(B + (1, r, r), dtype=f32)
        if self.sim.lidar is not None:  # (B, 1, N): a few KiB, so Bounded costs nothing there
            sensors[keys.LIDAR] = Bounded(0.0, 1.0, B + (1, self.sim.lidar.beams), dtype=f32)
        self.observation_spec = Composite(
            {
                **sensors,
                keys.POINTGOAL: Unbounded(B + (3,), dtype=f32),
                keys.PREV_ACTION: self._action_spec(prev=True),
                keys.PRIVILEGED: privileged,
                keys.EPISODE_METRICS: metrics,
            },
            shape=B,
        )
        self.action_spec = self._action_spec(prev=False)
        self.reward_spec = Unbounded(B + (1,), dtype=f32)
        self.done_spec = Composite(done=flag(1), terminated=flag(1), truncated=flag(1), shape=B)

    def _action_spec(self, prev: bool):
        """The action spec (``prev``: the ``prev_action`` observation's): Categorical (B,) or Bounded (B, 2) [v, ω]."""
        b = self.sim.num_envs
        if self.sim.velocity_control:
            low, high = (torch.as_tensor(x, dtype=torch.float32).expand(b, 2).clone()
                         for x in (self.sim.velocity_low, self.sim.velocity_high))
            return Bounded(low, high, shape=(b, 2), dtype=torch.float32)
        return Categorical(NUM_ACTIONS + 1 if prev else NUM_ACTIONS, shape=(b,), dtype=torch.int64)

    # --- TorchRL hooks ---------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        self.sim.seed(0 if seed is None else int(seed))

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        self._check_open("reset")
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict.get("_reset").reshape(self.sim.num_envs).cpu().numpy()
        self.sim.reset(mask)
        return self._observation()

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._check_open("step")
        action = tensordict.get(keys.ACTION).cpu().numpy()
        if not self.sim.velocity_control:
            action = action.reshape(self.sim.num_envs)
        self.sim.step(action)
        out = self._observation()
        sim = self.sim
        # SPEC §4 R_pointnav for users who want it without the transform stack; else 0 (transforms add the terms)
        reward = env_pointnav_reward(sim) if self.pointnav_reward else np.zeros(sim.num_envs, np.float32)
        out.set(keys.REWARD, torch.from_numpy(reward).unsqueeze(-1))
        out.set("terminated", torch.from_numpy(sim.terminated.copy()).unsqueeze(-1))
        out.set("truncated", torch.from_numpy(sim.truncated.copy()).unsqueeze(-1))
        out.set("done", torch.from_numpy(sim.done.copy()).unsqueeze(-1))
        return out

    def _observation(self) -> TensorDict:
        sim = self.sim
        mask = sim.crowd.mask
        c, s = np.cos(sim.pose[:, 2])[:, None], np.sin(sim.pose[:, 2])[:, None]
        pos_w = np.where(mask[..., None], sim.crowd.positions, 0.0)
        vel_w = np.where(mask[..., None], sim.crowd.velocities, 0.0)
        rel = pos_w - sim.pose[:, None, :2]
        pos_r = np.where(mask[..., None], np.stack([c * rel[..., 0] + s * rel[..., 1],
                                                    c * rel[..., 1] - s * rel[..., 0]], axis=-1), 0.0)
        vel_r = np.stack([c * vel_w[..., 0] + s * vel_w[..., 1], c * vel_w[..., 1] - s * vel_w[..., 0]], axis=-1)
        privileged = {
            "human_pos": _f32(pos_r),
            "human_vel": _f32(vel_r),
            "human_future": _f32(sim.human_futures_robot_frame()),
            "human_mask": torch.from_numpy(mask.copy()),
            "human_count": torch.from_numpy(mask.sum(-1, dtype=np.int64)[:, None]),
            "human_dist": _f32(sim.human_distances()),
            "human_pos_world": _f32(pos_w),
            "human_vel_world": _f32(vel_w),
            "geodesic_to_goal": _f32(sim.geodesic[:, None]),
            "geodesic_delta": _f32(sim.geodesic_delta[:, None]),
            "dist_to_goal": _f32(np.linalg.norm(sim.goal - sim.pose[:, :2], axis=-1)[:, None]),
            "static_collision": torch.from_numpy(sim.static_collision[:, None].copy()),
            "human_collision": torch.from_numpy(sim.human_collision[:, None].copy()),
            "success": torch.from_numpy(sim.success[:, None].copy()),
            "robot_pose": _f32(sim.pose),
            "goal_world": _f32(sim.goal),
            "scene_index": torch.from_numpy(sim.scene_index[:, None].copy()),
            "episode_index": torch.from_numpy(sim.episode_index[:, None].copy()),
        }
        metrics = {k: torch.from_numpy(np.array(v, np.int64 if k == "episode_index" else np.float32)[:, None])
                   for k, v in sim.episode_metrics().items()}
        sensors = {}
        if sim.depth is not None:
            sensors[keys.DEPTH] = torch.from_numpy(sim.depth[:, None].copy())
        if sim.lidar_scan is not None:
            sensors[keys.LIDAR] = torch.from_numpy(sim.lidar_scan[:, None].copy())
        return TensorDict(
            {
                **sensors,
                keys.POINTGOAL: _f32(sim.pointgoal()),
                keys.PREV_ACTION: _f32(sim.prev_action) if sim.velocity_control else torch.from_numpy(sim.prev_action.copy()),
                keys.PRIVILEGED: privileged,
                keys.EPISODE_METRICS: metrics,
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def close(self, *, raise_if_closed: bool = True) -> None:
        """Stop the sensors' worker threads (and free a GL context); the env cannot step after this."""
        # (TorchRL's own is_closed starts True on an EnvBase, so it cannot tell a closed env: a flag of ours)
        self._closed = True
        self.sim.close()
        super().close(raise_if_closed=raise_if_closed)

    def _check_open(self, call: str) -> None:
        if getattr(self, "_closed", False):
            raise RuntimeError(f"SocialNavEnv: {call}() after close(): create a new env")

    # --- convenience -----------------------------------------------------------------
    @property
    def scenes(self) -> list:
        return self.sim.world.scenes

    @property
    def navgrids(self) -> list:
        return self.sim.world.navgrids

    @property
    def episodes(self) -> list:
        return self.sim.world.episodes

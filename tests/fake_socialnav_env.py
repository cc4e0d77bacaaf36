"""A small batched stand-in for SocialNavEnv, for trainer tests only.

It emits the same tensordict contract as the real env (``falcon/keys.py``):
the policy inputs, every privileged key, the running per-episode metrics and
``done``/``terminated``/``truncated``, with proper specs and partial resets.
The world is an empty square room: the robot moves with the real discrete
actions, the depth image is an analytic ray cast to the room walls, humans
drift on straight lines bouncing off the walls. Cheap and fully seeded, so the
trainer mechanics (collection, GAE, checkpoints, resume) can be tested in
seconds without building datasets.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.data import Binary, Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase, TransformedEnv

from falcon import keys
from falcon.envs.transforms.pointnav import pointnav_reward
from falcon.envs.transforms.reward_config import RewardConfig
from falcon.envs.transforms.stack import build_reward_transforms

ROOM = 4.0  # metres, side of the square room (walls at 0 and ROOM)
STEP = 0.25  # metres per FORWARD
_R = RewardConfig()  # the release's R_pointnav weights
TURN = np.deg2rad(10.0)  # radians per TURN_LEFT / TURN_RIGHT
DT = 0.25  # seconds per step


class FakeSocialNavEnv(EnvBase):
    """Batched fake SocialNav env with ``num_envs`` sub-environments."""

    def __init__(self, num_envs: int = 4, resolution: int = 16, max_steps: int = 40, max_humans: int = 6,
                 horizon: int = 5, humans: bool = True, env_reward: str = "zero", seed: int = 0):
        super().__init__(batch_size=torch.Size([num_envs]))
        self.num_envs, self.res, self.max_steps = num_envs, resolution, max_steps
        self.max_humans, self.horizon, self.with_humans = max_humans, horizon, humans
        self.env_reward = env_reward  # "zero" (the reward stack adds the terms) or "pointnav"
        self.rng = np.random.default_rng(seed)
        b, m, h, r = num_envs, max_humans, horizon, resolution
        self.pose = np.zeros((b, 3))
        self.goal = np.zeros((b, 2))
        self.start_dist = np.ones(b)
        self.prev_geo = np.zeros(b)
        self.delta = np.zeros(b)  # metres, this step's change of the distance to the goal
        self.steps = np.zeros(b, dtype=np.int64)
        self.path = np.zeros(b)
        self.safe_steps = np.zeros(b)
        self.h_coll = np.zeros(b, dtype=bool)
        self.prev_action = np.zeros(b, dtype=np.int64)
        self.hpos = np.zeros((b, m, 2))
        self.hvel = np.zeros((b, m, 2))
        self.hmask = np.zeros((b, m), dtype=bool)
        self.episode_counter = 0
        self.episode_index = np.zeros(b, dtype=np.int64)
        scal = lambda dtype=torch.float32: Unbounded(shape=(b, 1), dtype=dtype)  # noqa: E731
        privileged = Composite(
            human_pos=Unbounded(shape=(b, m, 2)), human_vel=Unbounded(shape=(b, m, 2)),
            human_future=Unbounded(shape=(b, m, h, 2)), human_mask=Binary(n=m, shape=(b, m), dtype=torch.bool),
            human_count=Unbounded(shape=(b, 1), dtype=torch.int64), human_dist=Unbounded(shape=(b, m)),
            human_pos_world=Unbounded(shape=(b, m, 2)), human_vel_world=Unbounded(shape=(b, m, 2)),
            geodesic_to_goal=scal(), geodesic_delta=scal(), dist_to_goal=scal(),
            static_collision=Binary(n=1, shape=(b, 1), dtype=torch.bool),
            human_collision=Binary(n=1, shape=(b, 1), dtype=torch.bool),
            success=Binary(n=1, shape=(b, 1), dtype=torch.bool),
            robot_pose=Unbounded(shape=(b, 3)), goal_world=Unbounded(shape=(b, 2)),
            scene_index=Unbounded(shape=(b, 1), dtype=torch.int64),
            episode_index=Unbounded(shape=(b, 1), dtype=torch.int64), shape=(b,))
        metrics = Composite({name: scal() for name in keys.METRIC_NAMES}, shape=(b,))
        self.observation_spec = Composite({
            keys.DEPTH: Bounded(0.0, 1.0, shape=(b, 1, r, r)),
            keys.POINTGOAL: Unbounded(shape=(b, 3)),
            keys.PREV_ACTION: Categorical(5, shape=(b,), dtype=torch.int64),
            keys.PRIVILEGED: privileged, keys.EPISODE_METRICS: metrics}, shape=(b,))
        self.action_spec = Categorical(4, shape=(b,), dtype=torch.int64)
        self.reward_spec = Unbounded(shape=(b, 1))
        self.done_spec = Composite(done=Binary(n=1, shape=(b, 1), dtype=torch.bool),
                                   terminated=Binary(n=1, shape=(b, 1), dtype=torch.bool),
                                   truncated=Binary(n=1, shape=(b, 1), dtype=torch.bool), shape=(b,))

    # --- EnvBase -------------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        self.rng = np.random.default_rng(seed)

    def _reset(self, tensordict: TensorDict | None = None, **kwargs) -> TensorDict:
        rows = np.ones(self.num_envs, dtype=bool)
        if tensordict is not None and "_reset" in tensordict.keys():
            rows = tensordict["_reset"].reshape(self.num_envs).numpy().copy()
        idx = np.flatnonzero(rows)
        n = len(idx)
        self.pose[idx, :2] = self.rng.uniform(0.5, ROOM - 0.5, (n, 2))
        self.pose[idx, 2] = self.rng.uniform(-np.pi, np.pi, n)
        self.goal[idx] = self.rng.uniform(0.5, ROOM - 0.5, (n, 2))
        self.start_dist[idx] = np.linalg.norm(self.goal[idx] - self.pose[idx, :2], axis=-1)
        self.prev_geo[idx] = self.start_dist[idx]
        self.delta[idx] = 0.0
        self.steps[idx] = 0
        self.path[idx] = 0.0
        self.safe_steps[idx] = 0.0
        self.h_coll[idx] = False
        self.prev_action[idx] = 0
        counts = self.rng.integers(1, self.max_humans + 1, n) if self.with_humans else np.zeros(n, dtype=np.int64)
        self.hmask[idx] = np.arange(self.max_humans)[None] < counts[:, None]
        self.hpos[idx] = self.rng.uniform(0.3, ROOM - 0.3, (n, self.max_humans, 2))
        angle = self.rng.uniform(-np.pi, np.pi, (n, self.max_humans))
        self.hvel[idx] = np.stack([np.cos(angle), np.sin(angle)], -1) * self.rng.uniform(0.8, 1.2, (n, self.max_humans, 1))
        self.episode_index[idx] = self.episode_counter + np.arange(n)
        self.episode_counter += n
        zeros = np.zeros(self.num_envs, dtype=bool)
        return self._observe(zeros, zeros, zeros, None, zeros)

    def _step(self, tensordict: TensorDict) -> TensorDict:
        action = tensordict[keys.ACTION].reshape(self.num_envs).numpy()
        old_xy = self.pose[:, :2].copy()
        fwd = action == 1
        self.pose[:, 2] += TURN * (action == 2) - TURN * (action == 3)
        self.pose[:, 2] = (self.pose[:, 2] + np.pi) % (2 * np.pi) - np.pi
        target = self.pose[:, :2] + fwd[:, None] * STEP * np.stack([np.cos(self.pose[:, 2]), np.sin(self.pose[:, 2])], -1)
        clipped = np.clip(target, 0.25, ROOM - 0.25)
        slid = fwd & np.any(clipped != target, axis=-1)
        self.pose[:, :2] = clipped
        self.path += np.linalg.norm(clipped - old_xy, axis=-1)
        self.hpos += self.hvel * DT
        out = (self.hpos < 0.3) | (self.hpos > ROOM - 0.3)
        self.hvel = np.where(out, -self.hvel, self.hvel)
        self.hpos = np.clip(self.hpos, 0.3, ROOM - 0.3)
        self.steps += 1
        geo = np.linalg.norm(self.goal - self.pose[:, :2], axis=-1)
        success = (action == 0) & (geo < 0.2)
        dist = self._human_dist()
        touched = np.any(self.hmask & (dist < 0.55), axis=-1)
        self.h_coll |= touched
        self.safe_steps += ~np.any(self.hmask & (dist < 1.0), axis=-1)
        terminated = (action == 0) | touched
        truncated = (self.steps >= self.max_steps) & ~terminated
        self.delta = geo - self.prev_geo
        self.prev_geo = geo
        reward = (pointnav_reward(self.delta, success, _R.beta_distance, _R.slack, _R.beta_success)
                  if self.env_reward == "pointnav" else np.zeros(self.num_envs))
        self.prev_action = action + 1
        return self._observe(terminated, truncated, success, reward, slid, touched)

    # --- helpers ---------------------------------------------------------------------
    def _human_dist(self) -> np.ndarray:
        return np.linalg.norm(self.hpos - self.pose[:, None, :2], axis=-1)

    def _to_robot(self, xy: np.ndarray, translate: bool = True) -> np.ndarray:
        """World xy (B, ..., 2) into the robot frame (x forward, y left)."""
        shape = (self.num_envs,) + (1,) * (xy.ndim - 2) + (2,)
        rel = xy - self.pose[:, :2].reshape(shape) if translate else xy
        c, s = np.cos(self.pose[:, 2]).reshape(shape[:-1]), np.sin(self.pose[:, 2]).reshape(shape[:-1])
        return np.stack([c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1]], -1)

    def _depth(self) -> np.ndarray:
        """Distance along each column's ray to the room walls, same for every row."""
        angles = self.pose[:, 2:3] + np.linspace(np.pi / 4, -np.pi / 4, self.res)[None]
        dx, dy = np.cos(angles), np.sin(angles)
        x, y = self.pose[:, :1], self.pose[:, 1:2]
        with np.errstate(divide="ignore", invalid="ignore"):
            tx = np.where(dx > 0, (ROOM - x) / dx, np.where(dx < 0, -x / dx, np.inf))
            ty = np.where(dy > 0, (ROOM - y) / dy, np.where(dy < 0, -y / dy, np.inf))
        d = np.clip(np.minimum(tx, ty) / 10.0, 0.0, 1.0)
        return np.broadcast_to(d[:, None, None, :], (self.num_envs, 1, self.res, self.res)).astype(np.float32)

    def _observe(self, terminated, truncated, success, reward, slid, touched=None) -> TensorDict:
        b = self.num_envs
        f = lambda a: torch.as_tensor(np.asarray(a), dtype=torch.float32)  # noqa: E731
        col = lambda a, dtype=torch.float32: torch.as_tensor(np.asarray(a)).reshape(b, 1).to(dtype)  # noqa: E731
        touched = np.zeros(b, dtype=bool) if touched is None else touched
        rel = self._to_robot(self.goal)
        d = np.linalg.norm(rel, axis=-1)
        theta = np.arctan2(rel[:, 1], rel[:, 0])
        mask = self.hmask
        hpos = self._to_robot(self.hpos) * mask[..., None]
        hvel = self._to_robot(self.hvel, translate=False) * mask[..., None]
        k = np.arange(1, self.horizon + 1)[None, None, :, None]
        futures_world = np.clip(self.hpos[:, :, None] + self.hvel[:, :, None] * DT * k, 0.3, ROOM - 0.3)
        futures = self._to_robot(futures_world.reshape(b, -1, 2)).reshape(futures_world.shape) * mask[..., None, None]
        spl = success * self.start_dist / np.maximum(self.start_dist, self.path)
        t_star = self.start_dist / (STEP / DT)
        stl = success * t_star / np.maximum(t_star, self.steps * DT)
        psc = np.where(self.steps > 0, self.safe_steps / np.maximum(self.steps, 1), 1.0)
        metrics = {"success": success, "spl": spl, "stl": stl, "psc": psc, "h_coll": self.h_coll,
                   "path_length": self.path, "num_steps": self.steps, "episode_index": self.episode_index}
        privileged = {
            "human_pos": f(hpos), "human_vel": f(hvel), "human_future": f(futures),
            "human_mask": torch.as_tensor(mask.copy()), "human_count": col(mask.sum(-1), torch.int64),
            "human_dist": f(self._human_dist() * mask), "human_pos_world": f(self.hpos * mask[..., None]),
            "human_vel_world": f(self.hvel * mask[..., None]), "geodesic_to_goal": col(d),
            "geodesic_delta": col(self.delta),
            "dist_to_goal": col(d), "static_collision": col(slid, torch.bool),
            "human_collision": col(touched, torch.bool), "success": col(success, torch.bool),
            "robot_pose": f(self.pose.copy()), "goal_world": f(self.goal.copy()),
            "scene_index": col(np.zeros(b), torch.int64), "episode_index": col(self.episode_index, torch.int64)}
        out = TensorDict({
            keys.DEPTH: torch.from_numpy(self._depth().copy()),
            keys.POINTGOAL: f(np.stack([d, np.cos(theta), np.sin(theta)], -1)),
            keys.PREV_ACTION: torch.as_tensor(self.prev_action.copy()),
            keys.PRIVILEGED: TensorDict(privileged, batch_size=[b]),
            keys.EPISODE_METRICS: TensorDict({k_: col(v) for k_, v in metrics.items()}, batch_size=[b]),
            "done": col(terminated | truncated, torch.bool), "terminated": col(terminated, torch.bool),
            "truncated": col(truncated, torch.bool)}, batch_size=[b])
        if reward is not None:
            out[keys.REWARD] = col(reward)
        return out



def make_fake_env(env_cfg, reward_cfg, seed: int) -> TransformedEnv:
    """Same signature as ``falcon.envs.make_env.make_env``: the fake env plus the real reward stack.

    Reads ``num_envs``, ``resolution``, ``max_steps``, ``max_humans``,
    ``future_horizon`` and ``humans`` from ``env_cfg``.
    """
    base = FakeSocialNavEnv(num_envs=env_cfg.num_envs, resolution=env_cfg.resolution, max_steps=env_cfg.max_steps,
                            max_humans=env_cfg.max_humans, horizon=env_cfg.future_horizon, humans=env_cfg.humans,
                            seed=seed)
    return TransformedEnv(base, build_reward_transforms(reward_cfg))

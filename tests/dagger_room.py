"""TEST HELPER: the empty room of the DAgger tests and its env factory (importable in a collection worker)."""

from __future__ import annotations

import numpy as np
from env_fixtures import episode, room_world

from falcon.envs.make_env import make_env


def room_episodes(n: int, seed: int = 0, near: float = 1.0, far: float = 2.0) -> list:
    """``n`` episodes in the empty 8 x 6 m room, goals ``near``-``far`` metres from the start."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        start = rng.uniform([1.0, 1.0], [7.0, 5.0])
        bearing, distance = rng.uniform(0, 2 * np.pi), rng.uniform(near, far)
        goal = np.clip(start + distance * np.array([np.cos(bearing), np.sin(bearing)]), 0.6, [7.4, 5.4])
        out.append(episode(start, goal, yaw=rng.uniform(-np.pi, np.pi), episode_id=str(i)))
    return out


ROOM = room_world(room_episodes(40))


def room_factory(env_cfg, reward_cfg, seed):
    """``make_env`` on :data:`ROOM` (same signature as ``falcon.envs.make_env.make_env``)."""
    return make_env(env_cfg, reward_cfg, seed, world=ROOM)

"""The weights of the SPEC §4 reward: the one place their defaults are written.

:class:`RewardConfig` is the schema of the ``reward`` config group (its
options in ``conf/reward/`` hold only what they change), the default of
every reward-term transform's constructor and of the env's own
``env_reward=pointnav`` weights (:class:`falcon.envs.config.EnvConfig`).
No torch here, so that the env config can read it cheaply.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from falcon.errors import FalconInputError


@dataclasses.dataclass
class RewardConfig:
    """Weights of the SPEC §4 reward (the authors' values); 0.0 switches a part off (its key is still written)."""

    beta_distance: float = 1.5  # per metre of geodesic progress (-β_d·Δd)
    slack: float = 0.002  # constant cost per step
    beta_success: float = 10.0  # bonus on success
    beta_static_collision: float = 0.005  # per step whose forward move slid along an obstacle
    beta_human_collision: float = 0.015  # per step touching a human
    beta_proximity: float = 0.003  # per human closer than proximity_radius, times exp(-d/σ)
    proximity_radius: float = 2.0  # metres, centre to centre
    proximity_sigma: float = 2.0  # metres, σ of exp(-d/σ)
    beta_trajectory: float = 0.0005  # β_traj, divided by (k+1) for the future step k = 1..H
    trajectory_threshold: float = 0.05  # metres, the robot obstructs a future point closer than this
    goal_cancel_distance: float = 2.0  # metres (geodesic): no proximity / trajectory penalty this close to the goal

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> RewardConfig:
        """Build from a dict or OmegaConf node; unknown names raise :class:`FalconInputError`."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise FalconInputError(
                f"unknown key(s) {unknown}; accepted: {sorted(names)}", path="reward config", field=f"reward.{unknown[0]}"
            )
        return cls(**{k: values[k] for k in values})

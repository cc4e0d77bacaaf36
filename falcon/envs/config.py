"""Typed configuration of the SocialNav TorchRL environment: every default is written here (conf/env/ holds changes).

Every field has its unit in the comment. ``validate()`` raises
:class:`~falcon.errors.FalconInputError` naming the key and the accepted values,
so an impossible config fails at construction, not ten thousand steps later.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from falcon.envs.transforms.reward_config import RewardConfig
from falcon.sim.config import SimConfig, invalid

_REWARD = RewardConfig()  # the env's own R_pointnav weights default to the reward config's

DATASETS = ("social-proc-home", "social-proc-hall")
SPLITS = ("train", "val", "test")
ENV_REWARDS = ("zero", "pointnav")


@dataclass
class EnvConfig(SimConfig):
    """SocialNav environment settings: the simulator's (:class:`SimConfig`) plus the dataset and the env's own reward."""

    dataset: str = "social-proc-home"  # built-in dataset name, or a path to a *.json.gz episode file
    split: str = "train"  # dataset split: train | val | test
    scenes_dir: str | None = None  # folder the episode file's scene_id paths are relative to (episode files only)
    data_dir: str | None = None  # cache folder of the built-in datasets (default: $FALCON_DATA_DIR or ~/.cache/falcon-socialnav)
    env_reward: str = "zero"  # the env's own reward: zero (transforms add the terms) | pointnav
    pointnav_progress: float = _REWARD.beta_distance  # β_d, reward per metre of geodesic progress (env_reward=pointnav only)
    pointnav_slack: float = _REWARD.slack  # r_slack, penalty per step (env_reward=pointnav only)
    pointnav_success: float = _REWARD.beta_success  # β_succ, reward on success (env_reward=pointnav only)
    extra: dict = field(default_factory=dict)  # forwarded to the dataset builder (sizes), see falcon/sim/episodes/datasets.py
    max_episodes: int | None = None  # only the split's first N episodes (evaluation of a prefix: the rest is not prepared)

    def validate(self) -> EnvConfig:
        bad = invalid
        if self.split not in SPLITS:
            raise bad("split", self.split, " | ".join(SPLITS))
        if self.env_reward not in ENV_REWARDS:
            raise bad("env_reward", self.env_reward, " | ".join(ENV_REWARDS))
        if self.max_episodes is not None and (isinstance(self.max_episodes, bool) or not isinstance(self.max_episodes, int)
                                              or self.max_episodes < 1):
            raise bad("max_episodes", self.max_episodes, "an integer >= 1, or null (every episode of the split)")
        return super().validate()

"""The SPEC §4 reward as a stack of transforms, built from one config of weights.

``R_socialnav = R_pointnav - (r_coll + r_prox + r_traj)``: one leaf transform
per term (:mod:`~falcon.envs.transforms.pointnav`, ``collision``,
``proximity``, ``trajectory``), then running episode totals of the reward
and of every term (``keys.EPISODE_REWARD`` and ``keys.EPISODE_REWARD_TERMS``)
so that the trainer can log them at the steps where ``done`` is True.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, expand_as_right, unravel_key
from torchrl.data import Composite, TensorSpec
from torchrl.envs.transforms import Compose, RewardSum
from torchrl.envs.transforms.utils import _get_reset

from falcon import keys
from falcon.envs.transforms.collision import CollisionPenalty
from falcon.envs.transforms.pointnav import PointNavReward
from falcon.envs.transforms.proximity import ProximityPenalty
from falcon.envs.transforms.reward_config import RewardConfig
from falcon.envs.transforms.trajectory import TrajectoryObstructionPenalty
from falcon.errors import FalconInputError

__all__ = ["RewardConfig", "TERM_KEYS", "EpisodeSum", "build_reward_transforms"]

#: (term key, episode-total key) of every reward term, in stack order.
TERM_KEYS: tuple[tuple[NestedKey, NestedKey], ...] = tuple(
    (term, (keys.EPISODE_REWARD_TERMS, term[-1]))
    for term in (keys.R_POINTNAV, keys.R_COLLISION, keys.R_PROXIMITY, keys.R_TRAJECTORY)
)


class EpisodeSum(RewardSum):
    """:class:`~torchrl.envs.transforms.RewardSum` that also sums observation entries (the reward terms).

    The per-term values live in the observation spec (a second reward entry
    would make ``env.reward_key`` ambiguous), which plain ``RewardSum``
    rejects. The running total is reset to 0 at episode starts.

    Examples:
        >>> from falcon import keys
        >>> s = EpisodeSum(in_keys=[keys.R_PROXIMITY], out_keys=[(keys.EPISODE_REWARD_TERMS, "proximity")])
        >>> s.out_keys
        [('episode_reward_terms', 'proximity')]
    """

    def _input_leaf_spec(self, in_key: NestedKey) -> TensorSpec:
        parent = self.parent
        in_key = unravel_key(in_key)
        for spec in (parent.full_reward_spec, parent.full_observation_spec):
            if in_key in spec.keys(True, True):
                return spec[in_key]
        raise KeyError(f"EpisodeSum: {in_key!r} is neither in the reward spec nor in the observation spec of {parent}")

    def _generate_episode_reward_spec(self) -> Composite:
        parent = self.parent
        out = Composite(shape=parent.batch_size, device=parent.device)
        for in_key, out_key in zip(self.in_keys, self.out_keys, strict=True):
            out_key = unravel_key(out_key)
            node = out
            if isinstance(out_key, tuple):
                for part in out_key[:-1]:
                    if part not in node.keys():
                        node[part] = Composite(shape=parent.batch_size, device=parent.device)
                    node = node[part]
                leaf = out_key[-1]
            else:
                leaf = out_key
            node[leaf] = self._input_leaf_spec(in_key).clone()
        return out

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        for in_key, reset_key, out_key in zip(self.in_keys, self.reset_keys, self.out_keys, strict=True):
            _reset = _get_reset(reset_key, tensordict)
            value = tensordict.get(out_key, default=None)
            if value is None:
                value = self._input_leaf_spec(in_key).zero()
            else:
                value = torch.where(expand_as_right(~_reset, value), value, 0.0)
            tensordict_reset.set(out_key, value)
        return tensordict_reset


def build_reward_transforms(
    config: RewardConfig | Mapping[str, Any] | None = None, *, episode_sums: bool = True
) -> Compose:
    """The SPEC §4 reward stack: PointNav, collision, proximity, trajectory (+ episode totals).

    Append it to an env whose own reward is 0 and which emits the privileged
    keys of :mod:`falcon.keys`::

        env = TransformedEnv(base_env, build_reward_transforms(cfg.reward))

    Args:
        config: the weights (:class:`RewardConfig`, or a mapping of its fields); None gives SPEC §4's defaults.
        episode_sums: also track ``keys.EPISODE_REWARD`` and ``keys.EPISODE_REWARD_TERMS`` per episode.

    Examples:
        >>> stack = build_reward_transforms({"beta_trajectory": 0.0})
        >>> [type(t).__name__ for t in stack][:4]
        ['PointNavReward', 'CollisionPenalty', 'ProximityPenalty', 'TrajectoryObstructionPenalty']
    """
    if config is None:
        config = RewardConfig()
    elif isinstance(config, Mapping) or not isinstance(config, RewardConfig):
        if not isinstance(config, Mapping):
            try:
                config = dict(config)  # OmegaConf DictConfig and friends
            except (TypeError, ValueError):
                raise FalconInputError(
                    f"expected a RewardConfig or a mapping, got {type(config).__name__}", path="reward config"
                ) from None
        config = RewardConfig.from_mapping(config)
    terms = [
        PointNavReward(config.beta_distance, config.slack, config.beta_success),
        CollisionPenalty(config.beta_static_collision, config.beta_human_collision),
        ProximityPenalty(
            config.beta_proximity, config.proximity_radius, config.proximity_sigma, config.goal_cancel_distance
        ),
        TrajectoryObstructionPenalty(config.beta_trajectory, config.trajectory_threshold, config.goal_cancel_distance),
    ]
    if episode_sums:
        terms.append(EpisodeSum(in_keys=[keys.REWARD], out_keys=[keys.EPISODE_REWARD]))
        terms += [EpisodeSum(in_keys=[term], out_keys=[total]) for term, total in TERM_KEYS]
    return Compose(*terms)

"""Collision penalty (SPEC §4, part of R_scp): r_coll = β_s·I_static + β_h·I_human, from THIS step's flags."""

from __future__ import annotations

import dataclasses

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from falcon import keys
from falcon.envs.transforms.reward_config import RewardConfig
from falcon.envs.transforms.reward_term import RewardTerm, check_weight

_DEFAULT = RewardConfig()  # the constructors' defaults are the reward config's


class CollisionPenalty(RewardTerm):
    """Static and human collision penalty, subtracted from ``"reward"``, logged (positive) under ``keys.R_COLLISION``.

    The flags are the ones the env wrote for the step just taken (the
    authors' release read the previous step's flag, so the penalty never
    fired; SPEC §4).

    Args:
        beta_static_collision: penalty when a forward step slid along an obstacle.
        beta_human_collision: penalty when the robot touched a human at this step.
        Defaults: :class:`~falcon.envs.transforms.reward_config.RewardConfig`'s (SPEC §4).
        A weight of 0.0 switches its part off (the key is still written).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from falcon import keys
        >>> t = CollisionPenalty(beta_static_collision=0.005, beta_human_collision=0.015)
        >>> td = TensorDict({keys.STATIC_COLLISION: torch.tensor([[True], [False], [True]]),
        ...                  keys.HUMAN_COLLISION: torch.tensor([[False], [True], [True]]),
        ...                  "reward": torch.zeros(3, 1)}, batch_size=[3])
        >>> [round(r, 4) for r in t(td)["reward"].squeeze(-1).tolist()]
        [-0.005, -0.015, -0.02]
        >>> [round(r, 4) for r in td[keys.R_COLLISION].squeeze(-1).tolist()]
        [0.005, 0.015, 0.02]
    """

    @dataclasses.dataclass
    class _AcceptedKeys:
        """Tensordict keys of :class:`CollisionPenalty` (remap with ``set_keys``).

        Attributes:
            static_collision: (*B, 1) bool, this step's forward move slid along an obstacle.
            human_collision: (*B, 1) bool, this step the robot touched a human.
            reward: the summed reward entry the penalty is subtracted from.
            term: where the (positive) penalty is written.
        """

        static_collision: NestedKey = keys.STATIC_COLLISION
        human_collision: NestedKey = keys.HUMAN_COLLISION
        reward: NestedKey = keys.REWARD
        term: NestedKey = keys.R_COLLISION

    sign = -1.0
    input_fields = ("static_collision", "human_collision")

    def __init__(
        self,
        beta_static_collision: float = _DEFAULT.beta_static_collision,
        beta_human_collision: float = _DEFAULT.beta_human_collision,
    ) -> None:
        self.beta_static_collision = check_weight(beta_static_collision, "reward.beta_static_collision")
        self.beta_human_collision = check_weight(beta_human_collision, "reward.beta_human_collision")
        super().__init__()

    def _value(self, td: TensorDictBase) -> torch.Tensor:
        static = td.get(self.tensor_keys.static_collision).to(torch.get_default_dtype())
        human = td.get(self.tensor_keys.human_collision).to(static.dtype)
        return self.beta_static_collision * static + self.beta_human_collision * human

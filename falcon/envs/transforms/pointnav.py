"""PointNav reward (SPEC §4, paper eq. 3): R_pointnav = -β_d·Δd - r_slack + β_succ·I_succ."""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from falcon import keys
from falcon.envs.transforms.reward_config import RewardConfig
from falcon.envs.transforms.reward_term import RewardTerm, check_weight

_DEFAULT = RewardConfig()  # the constructors' defaults are the reward config's


def pointnav_reward(geodesic_delta, success, beta_distance: float, slack: float, beta_success: float):
    """R_pointnav = -β_d·Δd - r_slack + β_succ·I_succ, elementwise on numpy arrays or torch tensors alike.

    ``geodesic_delta``: d_t - d_{t-1} in metres; ``success``: bool. Parts with
    weight 0.0 are skipped rather than multiplied (0 * inf would be NaN).

    >>> import numpy as np
    >>> pointnav_reward(np.array([-0.25, 0.0]), np.array([False, True]), 1.5, 0.002, 10.0).round(4).tolist()
    [0.373, 9.998]
    """
    value = success * 0.0 - slack
    if beta_distance:
        value = value - beta_distance * geodesic_delta
    if beta_success:
        value = value + beta_success * success
    return value


def env_pointnav_reward(sim) -> np.ndarray:
    """(B,) float32 R_pointnav of a :class:`~falcon.sim.simulator.SocialNavSimulator`'s last step, ``env.pointnav_*`` weights."""
    cfg = sim.cfg
    return pointnav_reward(sim.geodesic_delta, sim.success, cfg.pointnav_progress, cfg.pointnav_slack,
                           cfg.pointnav_success).astype(np.float32)


class PointNavReward(RewardTerm):
    """Progress, slack and success bonus, added to ``"reward"`` and logged under ``keys.R_POINTNAV``.

    ``Δd`` is the change of geodesic distance to the goal at this step
    (``keys.GEODESIC_DELTA``, negative when the robot got closer), so progress
    earns ``-β_d·Δd > 0``. The env's own reward is 0 when this term is used.

    Args:
        beta_distance: weight of the geodesic progress, per metre.
        slack: constant cost per step.
        beta_success: bonus when the episode succeeds at this step.
        Defaults: :class:`~falcon.envs.transforms.reward_config.RewardConfig`'s (SPEC §4).
        A weight of 0.0 switches its part off (the key is still written).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from falcon import keys
        >>> t = PointNavReward(beta_distance=1.5, slack=0.002, beta_success=10.0)
        >>> td = TensorDict({keys.GEODESIC_DELTA: torch.tensor([[-0.25], [0.0]]),
        ...                  keys.SUCCESS: torch.tensor([[False], [True]]),
        ...                  "reward": torch.zeros(2, 1)}, batch_size=[2])
        >>> [round(r, 4) for r in t(td)["reward"].squeeze(-1).tolist()]
        [0.373, 9.998]
    """

    @dataclasses.dataclass
    class _AcceptedKeys:
        """Tensordict keys of :class:`PointNavReward` (remap with ``set_keys``).

        Attributes:
            geodesic_delta: (*B, 1) float, d_t - d_{t-1} in metres.
            success: (*B, 1) bool, the episode succeeded at this step.
            reward: the summed reward entry the term is added to.
            term: where the term's own value is written.
        """

        geodesic_delta: NestedKey = keys.GEODESIC_DELTA
        success: NestedKey = keys.SUCCESS
        reward: NestedKey = keys.REWARD
        term: NestedKey = keys.R_POINTNAV

    sign = 1.0
    input_fields = ("geodesic_delta", "success")

    def __init__(
        self,
        beta_distance: float = _DEFAULT.beta_distance,
        slack: float = _DEFAULT.slack,
        beta_success: float = _DEFAULT.beta_success,
    ) -> None:
        self.beta_distance = check_weight(beta_distance, "reward.beta_distance")
        self.slack = check_weight(slack, "reward.slack")
        self.beta_success = check_weight(beta_success, "reward.beta_success")
        super().__init__()

    def _value(self, td: TensorDictBase) -> torch.Tensor:
        dtype = torch.get_default_dtype()
        success = td.get(self.tensor_keys.success).to(dtype)
        delta = td.get(self.tensor_keys.geodesic_delta).to(dtype)
        return pointnav_reward(delta, success, self.beta_distance, self.slack, self.beta_success)

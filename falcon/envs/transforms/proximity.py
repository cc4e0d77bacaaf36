"""Proximity penalty (SPEC §4, part of R_scp): Σ over humans within the radius of β_prox·exp(-d/σ)."""

from __future__ import annotations

import dataclasses

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from falcon import keys
from falcon.envs.transforms.reward_config import RewardConfig
from falcon.envs.transforms.reward_term import RewardTerm, check_weight

_DEFAULT = RewardConfig()  # the constructors' defaults are the reward config's


class ProximityPenalty(RewardTerm):
    """Penalty for being close to humans, subtracted from ``"reward"``, logged (positive) under ``keys.R_PROXIMITY``.

    ``r_prox = Σ_i β_prox·exp(-d_i/σ)`` over the present humans with centre
    distance ``d_i < radius``; 0 when the geodesic distance to the goal is
    below ``goal_cancel_distance`` (a goal next to a human must stay reachable).

    Args:
        beta_proximity: weight per close human.
        proximity_radius: humans closer than this (metres, centre to centre) count.
        proximity_sigma: length scale σ of the exponential, metres.
        goal_cancel_distance: no penalty when the goal is within this geodesic distance, metres.
        Defaults: :class:`~falcon.envs.transforms.reward_config.RewardConfig`'s (SPEC §4).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from falcon import keys
        >>> t = ProximityPenalty(beta_proximity=0.003, proximity_radius=2.0, proximity_sigma=2.0)
        >>> td = TensorDict({keys.HUMAN_DIST: torch.tensor([[0.0, 1.0, 3.0], [0.0, 1.0, 3.0]]),
        ...                  keys.HUMAN_MASK: torch.tensor([[True, True, True], [True, True, True]]),
        ...                  keys.GEODESIC_TO_GOAL: torch.tensor([[5.0], [1.0]]),
        ...                  "reward": torch.zeros(2, 1)}, batch_size=[2])
        >>> [round(r, 5) for r in t(td)[keys.R_PROXIMITY].squeeze(-1).tolist()]  # 0.003 * (1 + e^-0.5); cancelled
        [0.00482, 0.0]
    """

    @dataclasses.dataclass
    class _AcceptedKeys:
        """Tensordict keys of :class:`ProximityPenalty` (remap with ``set_keys``).

        Attributes:
            human_dist: (*B, M) float, robot-human centre distances in metres.
            human_mask: (*B, M) bool, True where the human exists.
            geodesic_to_goal: (*B, 1) float, geodesic distance to the goal in metres.
            reward: the summed reward entry the penalty is subtracted from.
            term: where the (positive) penalty is written.
        """

        human_dist: NestedKey = keys.HUMAN_DIST
        human_mask: NestedKey = keys.HUMAN_MASK
        geodesic_to_goal: NestedKey = keys.GEODESIC_TO_GOAL
        reward: NestedKey = keys.REWARD
        term: NestedKey = keys.R_PROXIMITY

    sign = -1.0
    input_fields = ("human_dist", "human_mask", "geodesic_to_goal")

    def __init__(
        self,
        beta_proximity: float = _DEFAULT.beta_proximity,
        proximity_radius: float = _DEFAULT.proximity_radius,
        proximity_sigma: float = _DEFAULT.proximity_sigma,
        goal_cancel_distance: float = _DEFAULT.goal_cancel_distance,
    ) -> None:
        self.beta_proximity = check_weight(beta_proximity, "reward.beta_proximity")
        self.proximity_radius = check_weight(proximity_radius, "reward.proximity_radius")
        self.proximity_sigma = check_weight(proximity_sigma, "reward.proximity_sigma", positive=True)
        self.goal_cancel_distance = check_weight(goal_cancel_distance, "reward.goal_cancel_distance")
        super().__init__()

    def _value(self, td: TensorDictBase) -> torch.Tensor:
        dist = td.get(self.tensor_keys.human_dist).to(torch.get_default_dtype())
        close = td.get(self.tensor_keys.human_mask) & (dist < self.proximity_radius)
        # where() rather than a product: absent humans may carry any distance.
        per_human = torch.where(close, torch.exp(-dist / self.proximity_sigma), torch.zeros_like(dist))
        value = self.beta_proximity * per_human.sum(-1, keepdim=True)
        near_goal = td.get(self.tensor_keys.geodesic_to_goal) < self.goal_cancel_distance
        return torch.where(near_goal, torch.zeros_like(value), value)

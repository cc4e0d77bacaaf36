"""Trajectory-obstruction penalty (SPEC §4, part of R_scp): Σ_i Σ_k β_traj/(k+1) where the robot blocks a future position."""

from __future__ import annotations

import dataclasses

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from falcon import keys
from falcon.envs.transforms.reward_config import RewardConfig
from falcon.envs.transforms.reward_term import RewardTerm, check_weight

_DEFAULT = RewardConfig()  # the constructors' defaults are the reward config's


class TrajectoryObstructionPenalty(RewardTerm):
    """Penalty for standing on humans' future paths, subtracted from ``"reward"``, logged (positive) under ``keys.R_TRAJECTORY``.

    ``r_traj = Σ_i Σ_{k=1..H} β_traj/(k+1)·[‖p_robot - p̃_i(t+k)‖ < threshold]``
    over the present humans. The futures are in the robot frame
    (``keys.HUMAN_FUTURE``, ``(*B, M, H, 2)``, index ``k-1`` holds ``t+k``),
    so the robot sits at the origin and the distance is the future point's
    norm. Nearer futures weigh more. 0 when the geodesic distance to the goal
    is below ``goal_cancel_distance``.

    Args:
        beta_trajectory: weight β_traj.
        trajectory_threshold: the robot obstructs a future point closer than this, metres.
        goal_cancel_distance: no penalty when the goal is within this geodesic distance, metres.
        Defaults: :class:`~falcon.envs.transforms.reward_config.RewardConfig`'s (SPEC §4).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from falcon import keys
        >>> t = TrajectoryObstructionPenalty(beta_trajectory=0.0005, trajectory_threshold=0.05)
        >>> future = torch.ones(1, 1, 3, 2)  # one human, H = 3
        >>> future[0, 0, 0] = 0.0   # at the robot at t+1: 0.0005 / 2
        >>> future[0, 0, 2] = 0.01  # and at t+3: 0.0005 / 4
        >>> td = TensorDict({keys.HUMAN_FUTURE: future, keys.HUMAN_MASK: torch.tensor([[True]]),
        ...                  keys.GEODESIC_TO_GOAL: torch.tensor([[5.0]]),
        ...                  "reward": torch.zeros(1, 1)}, batch_size=[1])
        >>> [round(r, 6) for r in t(td)[keys.R_TRAJECTORY].squeeze(-1).tolist()]
        [0.000375]
    """

    @dataclasses.dataclass
    class _AcceptedKeys:
        """Tensordict keys of :class:`TrajectoryObstructionPenalty` (remap with ``set_keys``).

        Attributes:
            human_future: (*B, M, H, 2) float, future positions t+1..t+H in the robot frame, metres.
            human_mask: (*B, M) bool, True where the human exists.
            geodesic_to_goal: (*B, 1) float, geodesic distance to the goal in metres.
            reward: the summed reward entry the penalty is subtracted from.
            term: where the (positive) penalty is written.
        """

        human_future: NestedKey = keys.HUMAN_FUTURE
        human_mask: NestedKey = keys.HUMAN_MASK
        geodesic_to_goal: NestedKey = keys.GEODESIC_TO_GOAL
        reward: NestedKey = keys.REWARD
        term: NestedKey = keys.R_TRAJECTORY

    sign = -1.0
    input_fields = ("human_future", "human_mask", "geodesic_to_goal")

    def __init__(
        self,
        beta_trajectory: float = _DEFAULT.beta_trajectory,
        trajectory_threshold: float = _DEFAULT.trajectory_threshold,
        goal_cancel_distance: float = _DEFAULT.goal_cancel_distance,
    ) -> None:
        self.beta_trajectory = check_weight(beta_trajectory, "reward.beta_trajectory")
        self.trajectory_threshold = check_weight(trajectory_threshold, "reward.trajectory_threshold")
        self.goal_cancel_distance = check_weight(goal_cancel_distance, "reward.goal_cancel_distance")
        super().__init__()

    def _value(self, td: TensorDictBase) -> torch.Tensor:
        future = td.get(self.tensor_keys.human_future).to(torch.get_default_dtype())
        mask = td.get(self.tensor_keys.human_mask)
        horizon = future.shape[-2]
        hit = (torch.linalg.vector_norm(future, dim=-1) < self.trajectory_threshold) & mask.unsqueeze(-1)
        # k = 1..H lives at index k-1, so the weight 1/(k+1) is 1/(index+2).
        decay = 1.0 / torch.arange(2, horizon + 2, dtype=future.dtype, device=future.device)
        value = self.beta_trajectory * (hit.to(future.dtype) * decay).sum(dim=(-2, -1)).unsqueeze(-1)
        near_goal = td.get(self.tensor_keys.geodesic_to_goal) < self.goal_cancel_distance
        return torch.where(near_goal, torch.zeros_like(value), value)

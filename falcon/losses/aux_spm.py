"""SPEC §6 auxiliary losses of the Spatial-Temporal Precognition Module: count, position, trajectory.

Each reads a head output (``keys.AUX_*``) and the privileged target of the
same time step, shaped ``(B, T, ...)`` or ``(B, ...)``. Position and
trajectory losses are the paper's (1/|M|) Σ ‖·‖²: the squared error summed
over a human's coordinates (and, for the trajectory, over the H future
steps), averaged over the present humans only
(``keys.HUMAN_MASK``): a batch without humans gives a loss of exactly 0.0
that is still part of the graph (no NaN), and the authors' standardise-then-sum
defect (an identically zero loss) cannot happen.
"""

from __future__ import annotations

import dataclasses

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey

from falcon import keys
from falcon.losses.aux_common import AuxLoss, masked_mean


class CountLoss(AuxLoss):
    """Cross-entropy of the human-count logits over 0..M against ``keys.HUMAN_COUNT``.

    Returns ``loss_aux_count`` and ``aux_count_accuracy`` (fraction of steps
    whose arg-max count is right).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from falcon import keys
        >>> logits = torch.tensor([[0.0, 10.0, 0.0], [10.0, 0.0, 0.0]])
        >>> td = TensorDict({keys.AUX_COUNT_LOGITS: logits, keys.HUMAN_COUNT: torch.tensor([[1], [2]])}, [2])
        >>> out = CountLoss()(td)
        >>> out["aux_count_accuracy"].item()
        0.5
    """

    default_name = "count"

    @dataclasses.dataclass
    class _AcceptedKeys:
        """Tensordict keys of :class:`CountLoss` (remap with ``set_keys``).

        Attributes:
            logits: (*batch, M+1) head output, logits over 0..M humans.
            count: (*batch, 1) int64, the number of humans present.
        """

        logits: NestedKey = keys.AUX_COUNT_LOGITS
        count: NestedKey = keys.HUMAN_COUNT

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        logits = tensordict.get(self.tensor_keys.logits)
        count = tensordict.get(self.tensor_keys.count).reshape(logits.shape[:-1]).long()
        batch = logits.shape[:-1]
        nll = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), count.reshape(-1), reduction="none")
        step = self._step_mask(tensordict, batch)
        loss = masked_mean(nll.reshape(batch), step)
        with torch.no_grad():
            correct = (logits.argmax(-1) == count).to(logits.dtype)
            accuracy = masked_mean(correct, step)
        return TensorDict({self.loss_key: loss, self.metric_key("accuracy"): accuracy.detach()}, [])


class PositionLoss(AuxLoss):
    """Masked MSE of the M×2 human positions (robot frame, metres) against ``keys.HUMAN_POS``.

    The paper's (1/|M|) Σ_i ‖p̂_i − p_i‖²: squared errors summed over x and y,
    averaged over the present humans (and steps) only.
    Returns ``loss_aux_position``, ``aux_position_error`` (mean Euclidean
    error over present humans, metres; 0 when none) and ``aux_position_humans``
    (how many human-steps were present).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from falcon import keys
        >>> td = TensorDict({keys.AUX_HUMAN_POS: torch.tensor([[[3.0, 4.0], [9.0, 9.0]]]),
        ...                  keys.HUMAN_POS: torch.zeros(1, 2, 2),
        ...                  keys.HUMAN_MASK: torch.tensor([[True, False]])}, [1])
        >>> out = PositionLoss()(td)
        >>> out["loss_aux_position"].item(), out["aux_position_error"].item()  # 9 + 16 for one human, 5 m
        (25.0, 5.0)
    """

    default_name = "position"

    @dataclasses.dataclass
    class _AcceptedKeys:
        """Tensordict keys of :class:`PositionLoss` (remap with ``set_keys``).

        Attributes:
            prediction: (*batch, M, 2) head output, metres, robot frame.
            target: (*batch, M, 2) true positions, metres, robot frame.
            human_mask: (*batch, M) bool, True where the human exists.
        """

        prediction: NestedKey = keys.AUX_HUMAN_POS
        target: NestedKey = keys.HUMAN_POS
        human_mask: NestedKey = keys.HUMAN_MASK

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        pred, target, valid = self._masked_human_targets(tensordict, event_dims=1)
        loss = masked_mean((pred - target).pow(2).sum(-1), valid)
        with torch.no_grad():
            error = masked_mean(torch.linalg.vector_norm(pred - target, dim=-1), valid)
        return TensorDict(
            {
                self.loss_key: loss,
                self.metric_key("error"): error.detach(),
                self.metric_key("humans"): valid.sum().to(pred.dtype).detach(),
            },
            [],
        )


class TrajectoryLoss(AuxLoss):
    """Masked MSE of the M×H×2 future positions (robot frame, metres) against ``keys.HUMAN_FUTURE``.

    The paper's (1/|M|) Σ_i Σ_k ‖p̂_i,t+k − p_i,t+k‖²: squared errors summed
    over x, y and the H future steps, averaged over the present humans (and
    steps) only. Returns ``loss_aux_trajectory``, ``aux_trajectory_ade`` (average
    displacement error over present humans and steps, metres) and
    ``aux_trajectory_fde`` (error at the last step t+H, metres).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from falcon import keys
        >>> pred = torch.zeros(1, 1, 2, 2)
        >>> pred[0, 0, 1] = torch.tensor([0.6, 0.8])  # 1 m off at t+2 only
        >>> td = TensorDict({keys.AUX_HUMAN_FUTURE: pred, keys.HUMAN_FUTURE: torch.zeros(1, 1, 2, 2),
        ...                  keys.HUMAN_MASK: torch.tensor([[True]])}, [1])
        >>> out = TrajectoryLoss()(td)
        >>> [round(out[k].item(), 4) for k in ("loss_aux_trajectory", "aux_trajectory_ade", "aux_trajectory_fde")]
        [1.0, 0.5, 1.0]
    """

    default_name = "trajectory"

    @dataclasses.dataclass
    class _AcceptedKeys:
        """Tensordict keys of :class:`TrajectoryLoss` (remap with ``set_keys``).

        Attributes:
            prediction: (*batch, M, H, 2) head output, metres, robot frame.
            target: (*batch, M, H, 2) true future positions t+1..t+H, metres, robot frame.
            human_mask: (*batch, M) bool, True where the human exists.
        """

        prediction: NestedKey = keys.AUX_HUMAN_FUTURE
        target: NestedKey = keys.HUMAN_FUTURE
        human_mask: NestedKey = keys.HUMAN_MASK

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        pred, target, valid = self._masked_human_targets(tensordict, event_dims=2)
        loss = masked_mean((pred - target).pow(2).sum((-1, -2)), valid)
        with torch.no_grad():
            dist = torch.linalg.vector_norm(pred - target, dim=-1)  # (*batch, M, H)
            ade = masked_mean(dist, valid.unsqueeze(-1))
            fde = masked_mean(dist[..., -1], valid)
        return TensorDict(
            {self.loss_key: loss, self.metric_key("ade"): ade.detach(), self.metric_key("fde"): fde.detach()}, []
        )

"""SPEC §9 Proximity-Aware auxiliary losses (Cancelli et al. 2023): risk estimation and social compass.

Targets are computed here from the privileged human positions (robot frame,
``keys.HUMAN_POS``, ``keys.HUMAN_MASK``), so the env needs no extra keys:

- risk = max(1 - d_min / d_thr, 0), d_min the centre distance of the closest
  present human (0 when there is none);
- compass = the same proximity per angular sector around the robot: S equal
  sectors, sector 0 centred on the robot's forward axis (+x), counted
  counter-clockwise; each holds the largest proximity of the humans in it.
"""

from __future__ import annotations

import dataclasses
import math

import torch
import torch.nn.functional as F
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey

from falcon import keys
from falcon.auxiliary.config import AuxConfig
from falcon.errors import FalconInputError
from falcon.losses.aux_common import AuxLoss, masked_mean

LOSS_TYPES = ("mse", "bce")
RISK_DISTANCE = 2.0  # d_thr, metres: humans farther than this carry no risk (Cancelli et al. 2023)
_SECTORS = AuxConfig.num_sectors  # the compass's default sectors are the aux config's


def _proximity(pos: torch.Tensor, mask: torch.Tensor, risk_distance: float) -> torch.Tensor:
    """(*batch, M) max(1 - d/d_thr, 0) per human, 0 where absent."""
    pos = torch.where(mask.to(torch.bool).unsqueeze(-1), pos, torch.zeros_like(pos))
    dist = torch.linalg.vector_norm(pos, dim=-1)
    prox = (1.0 - dist / risk_distance).clamp_min(0.0)
    return torch.where(mask.to(torch.bool), prox, torch.zeros_like(prox))


def risk_target(pos: torch.Tensor, mask: torch.Tensor, risk_distance: float = RISK_DISTANCE) -> torch.Tensor:
    """(*batch, 1) risk = max(1 - d_min/d_thr, 0) from (*batch, M, 2) robot-frame positions and (*batch, M) mask.

    Examples:
        >>> import torch
        >>> risk_target(torch.tensor([[[0.5, 0.0], [0.0, 3.0]]]), torch.tensor([[True, True]])).tolist()
        [[0.75]]
    """
    # max over humans of (1 - d/d_thr)+ is (1 - d_min/d_thr)+; no humans gives 0.
    return _proximity(pos, mask, risk_distance).amax(dim=-1, keepdim=True)


def compass_target(
    pos: torch.Tensor, mask: torch.Tensor, num_sectors: int = _SECTORS, risk_distance: float = RISK_DISTANCE
) -> torch.Tensor:
    """(*batch, S) per-sector proximity: the largest max(1 - d/d_thr, 0) of the present humans in each sector.

    Sector ``s`` covers bearings ``[(s - 1/2)·2π/S, (s + 1/2)·2π/S)`` (robot frame,
    counter-clockwise from forward).

    Examples:
        >>> import torch
        >>> pos = torch.tensor([[[1.0, 0.0], [0.0, -0.5]]])  # ahead at 1 m, right at 0.5 m
        >>> compass_target(pos, torch.tensor([[True, True]]), num_sectors=4).tolist()
        [[0.5, 0.0, 0.0, 0.75]]
    """
    width = 2.0 * math.pi / num_sectors
    pos = torch.where(mask.to(torch.bool).unsqueeze(-1), pos, torch.zeros_like(pos))  # absent slots: any value
    bearing = torch.atan2(pos[..., 1], pos[..., 0])
    sector = torch.remainder(bearing + 0.5 * width, 2.0 * math.pi).div(width).floor().long().clamp(0, num_sectors - 1)
    prox = _proximity(pos, mask, risk_distance)  # (*batch, M), >= 0
    per_sector = F.one_hot(sector, num_sectors).to(prox.dtype) * prox.unsqueeze(-1)  # (*batch, M, S)
    if per_sector.shape[-2] == 0:  # no human slots at all
        return per_sector.sum(-2)
    return per_sector.amax(dim=-2)


def _check_params(loss_type: str, risk_distance: float, owner: str) -> tuple[str, float]:
    if loss_type not in LOSS_TYPES:
        raise FalconInputError(f"invalid value {loss_type!r}; accepted: {' | '.join(LOSS_TYPES)}", field=f"{owner}.loss_type")
    try:
        risk_distance = float(risk_distance)
    except (TypeError, ValueError):
        risk_distance = float("nan")
    if not (math.isfinite(risk_distance) and risk_distance > 0):
        raise FalconInputError(f"invalid value {risk_distance!r}; accepted: metres > 0", field=f"{owner}.risk_distance")
    return loss_type, risk_distance


def _regression(pred: torch.Tensor, target: torch.Tensor, loss_type: str) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-element loss and the predicted value in [0, 1] (sigmoid of the logit for ``bce``)."""
    if loss_type == "bce":
        return F.binary_cross_entropy_with_logits(pred, target, reduction="none"), torch.sigmoid(pred)
    return (pred - target).pow(2), pred


class RiskLoss(AuxLoss):
    """Risk estimation: regress max(1 - d_min/d_thr, 0) of the closest human.

    Args:
        loss_type: ``"mse"`` (the head outputs the risk) or ``"bce"`` (the head
            outputs a logit; soft-target binary cross-entropy).
        risk_distance: d_thr, metres: humans farther than this carry no risk (default :data:`RISK_DISTANCE`).
        name: overrides ``risk`` in the output keys.

    Returns ``loss_aux_risk`` and ``aux_risk_error`` (mean absolute error of the predicted risk).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from falcon import keys
        >>> td = TensorDict({keys.AUX_RISK: torch.tensor([[0.5]]), keys.HUMAN_POS: torch.tensor([[[1.0, 0.0]]]),
        ...                  keys.HUMAN_MASK: torch.tensor([[True]])}, [1])
        >>> RiskLoss(risk_distance=2.0)(td)["loss_aux_risk"].item()  # target 0.5
        0.0
    """

    default_name = "risk"

    @dataclasses.dataclass
    class _AcceptedKeys:
        """Tensordict keys of :class:`RiskLoss` (remap with ``set_keys``).

        Attributes:
            prediction: (*batch, 1) head output (risk, or its logit for ``bce``).
            human_pos: (*batch, M, 2) robot-frame positions, metres.
            human_mask: (*batch, M) bool, True where the human exists.
        """

        prediction: NestedKey = keys.AUX_RISK
        human_pos: NestedKey = keys.HUMAN_POS
        human_mask: NestedKey = keys.HUMAN_MASK

    def __init__(self, loss_type: str = "mse", risk_distance: float = RISK_DISTANCE, *, name: str | None = None) -> None:
        self.loss_type, self.risk_distance = _check_params(loss_type, risk_distance, "aux.risk")
        super().__init__(name=name)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        pred = tensordict.get(self.tensor_keys.prediction)
        pos = tensordict.get(self.tensor_keys.human_pos).to(pred.dtype)
        target = risk_target(pos, tensordict.get(self.tensor_keys.human_mask), self.risk_distance)
        per_step, value = _regression(pred, target, self.loss_type)
        step = self._step_mask(tensordict, pred.shape[:-1])
        step = None if step is None else step.unsqueeze(-1)
        loss = masked_mean(per_step, step)
        with torch.no_grad():
            error = masked_mean((value - target).abs(), step)
        return TensorDict({self.loss_key: loss, self.metric_key("error"): error.detach()}, [])


class CompassLoss(AuxLoss):
    """Social compass: regress the per-sector proximity of :func:`compass_target`.

    Args:
        num_sectors: S, sectors around the robot (default ``aux.num_sectors``); must match the head's output width.
        loss_type: ``"mse"`` (the head outputs proximities) or ``"bce"`` (logits).
        risk_distance: d_thr, metres (default :data:`RISK_DISTANCE`).
        name: overrides ``compass`` in the output keys.

    Returns ``loss_aux_compass`` and ``aux_compass_error`` (mean absolute error over sectors).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from falcon import keys
        >>> td = TensorDict({keys.AUX_COMPASS: torch.zeros(1, 4), keys.HUMAN_POS: torch.tensor([[[1.0, 0.0]]]),
        ...                  keys.HUMAN_MASK: torch.tensor([[True]])}, [1])
        >>> CompassLoss(num_sectors=4)(td)["loss_aux_compass"].item()  # target [0.5, 0, 0, 0]
        0.0625
    """

    default_name = "compass"

    @dataclasses.dataclass
    class _AcceptedKeys:
        """Tensordict keys of :class:`CompassLoss` (remap with ``set_keys``).

        Attributes:
            prediction: (*batch, S) head output (proximities, or logits for ``bce``).
            human_pos: (*batch, M, 2) robot-frame positions, metres.
            human_mask: (*batch, M) bool, True where the human exists.
        """

        prediction: NestedKey = keys.AUX_COMPASS
        human_pos: NestedKey = keys.HUMAN_POS
        human_mask: NestedKey = keys.HUMAN_MASK

    def __init__(
        self, num_sectors: int = _SECTORS, loss_type: str = "mse", risk_distance: float = RISK_DISTANCE, *,
        name: str | None = None,
    ) -> None:
        self.loss_type, self.risk_distance = _check_params(loss_type, risk_distance, "aux.compass")
        if isinstance(num_sectors, bool) or not isinstance(num_sectors, int) or num_sectors < 1:
            raise FalconInputError(f"invalid value {num_sectors!r}; accepted: an integer >= 1", field="aux.compass.num_sectors")
        self.num_sectors = num_sectors
        super().__init__(name=name)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        pred = tensordict.get(self.tensor_keys.prediction)
        if pred.shape[-1] != self.num_sectors:
            raise FalconInputError(
                f"the compass head outputs {pred.shape[-1]} sectors but the loss expects {self.num_sectors}; "
                "accepted: the same num_sectors for head and loss",
                field="aux.compass.num_sectors",
            )
        pos = tensordict.get(self.tensor_keys.human_pos).to(pred.dtype)
        target = compass_target(pos, tensordict.get(self.tensor_keys.human_mask), self.num_sectors, self.risk_distance)
        per_sector, value = _regression(pred, target, self.loss_type)
        step = self._step_mask(tensordict, pred.shape[:-1])
        step = None if step is None else step.unsqueeze(-1)
        loss = masked_mean(per_sector, step)
        with torch.no_grad():
            error = masked_mean((value - target).abs(), step)
        return TensorDict({self.loss_key: loss, self.metric_key("error"): error.detach()}, [])

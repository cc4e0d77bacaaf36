"""What every auxiliary loss shares: remappable keys, a name, validity masks, masked means.

An auxiliary loss is a :class:`~torchrl.objectives.LossModule` that reads a
head's output and its privileged target from a tensordict shaped ``(B, T)``
(whole sequences) or ``(B,)`` and returns ``loss_aux_<name>`` plus detached
metrics ``aux_<name>_<metric>``. Padded time steps, marked False in
``("collector", "mask")`` (TorchRL's padded slices), are left out.
"""

from __future__ import annotations

import dataclasses

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from falcon.errors import FalconInputError


class AuxLoss(LossModule):
    """Base class of the auxiliary losses (not used on its own).

    Args:
        name: the ``<name>`` in ``loss_aux_<name>`` and ``aux_<name>_<metric>``
            (default: the class's ``default_name``).
    """

    default_name: str = "aux"
    #: only padding masks exclude steps ("shifted_valid" is about bootstrapped values, not aux targets)
    _loss_mask_key = ("collector", "mask")

    def __init__(self, *, name: str | None = None) -> None:
        super().__init__()
        name = self.default_name if name is None else name
        if not isinstance(name, str) or not name.isidentifier():
            raise FalconInputError(f"invalid name {name!r}; accepted: a Python identifier", field="aux loss name")
        self.name = name

    def set_keys(self, **kwargs: NestedKey) -> None:
        """Remap tensordict keys (``None`` restores the default); unknown names raise :class:`FalconInputError`."""
        fields = sorted(f.name for f in dataclasses.fields(self._AcceptedKeys))
        unknown = sorted(set(kwargs) - set(fields))
        if unknown:
            raise FalconInputError(
                f"{type(self).__name__}.set_keys: unknown key name(s) {unknown}; accepted: {fields}", field=unknown[0]
            )
        super().set_keys(**kwargs)

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass  # no value estimator behind an aux loss

    @property
    def in_keys(self) -> list[NestedKey]:
        return [getattr(self.tensor_keys, f.name) for f in dataclasses.fields(self._AcceptedKeys)]

    @property
    def loss_key(self) -> str:
        return f"loss_aux_{self.name}"

    def metric_key(self, metric: str) -> str:
        return f"aux_{self.name}_{metric}"

    def _step_mask(self, td: TensorDictBase, batch_shape: torch.Size) -> torch.Tensor | None:
        """(*batch) bool of the time steps that count, or None when every step counts."""
        mask = None
        for key in self._loss_mask_keys():
            value = td.get(key, None)
            if value is None:
                continue
            while value.ndim > len(batch_shape) and value.shape[-1] == 1:
                value = value.squeeze(-1)
            value = value.to(torch.bool).expand(batch_shape)
            mask = value if mask is None else mask & value
        return mask

    def _masked_human_targets(self, td: TensorDictBase, event_dims: int):
        """Prediction, target and (*batch, M) validity of a per-human regression head.

        ``event_dims`` counts the trailing dims after the human axis (1 for (M, 2),
        2 for (M, H, 2)). Absent slots may hold anything (even NaN): they are
        replaced by the detached prediction before any arithmetic, else 0 * NaN
        poisons the gradient even though ``where`` drops the value.
        """
        pred = td.get(self.tensor_keys.prediction)
        target = td.get(self.tensor_keys.target).to(pred.dtype)
        valid = td.get(self.tensor_keys.human_mask).to(torch.bool)
        step = self._step_mask(td, pred.shape[: -(event_dims + 1)])
        if step is not None:
            valid = valid & step.unsqueeze(-1)
        target = torch.where(valid[(...,) + (None,) * event_dims], target, pred.detach())
        return pred, target, valid


def masked_mean(values: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Mean of ``values`` where ``mask`` holds; 0.0 (still in the graph) when nothing is selected.

    ``where`` rather than a product so that masked-out NaN/inf never reach the
    forward or the backward pass.
    """
    if mask is None:
        return values.mean()
    mask = mask.expand_as(values)
    selected = torch.where(mask, values, torch.zeros_like(values))
    return selected.sum() / mask.sum().clamp_min(1).to(values.dtype)

"""The common shape of every SPEC §4 reward term: a leaf TorchRL transform.

A reward term reads privileged inputs from the step's output, computes one
``(*B, 1)`` value, writes it under its own key (registered in the observation
spec, so it is logged and travels with the data without making a second
reward entry) and adds it to (bonus) or subtracts it from (penalty) the
``"reward"`` entry. Penalties are stored as positive values.

Keys are declared in a nested ``_AcceptedKeys`` dataclass per subclass and can
be remapped with :meth:`RewardTerm.set_keys`, the way TorchRL loss modules do.
"""

from __future__ import annotations

import dataclasses
import math

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.data import Composite, TensorSpec, Unbounded
from torchrl.envs.transforms import Transform

from falcon.errors import FalconInputError


def check_weight(value: float, field: str, *, positive: bool = False) -> float:
    """Validate one reward parameter: a finite float, >= 0 (or > 0 with ``positive``).

    Raises :class:`FalconInputError` naming ``field`` (the config key) otherwise.
    """
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise FalconInputError(f"expected a number, got {value!r}", path="reward config", field=field) from None
    if not math.isfinite(value) or value < 0.0 or (positive and value == 0.0):
        accepted = "a finite number > 0" if positive else "a finite number >= 0 (0.0 = off)"
        raise FalconInputError(f"invalid value {value!r}; accepted: {accepted}", path="reward config", field=field)
    return value


class RewardTerm(Transform):
    """Base class of the reward-term transforms (not used on its own).

    Subclasses define ``_AcceptedKeys`` (with at least ``reward`` and ``term``
    fields plus their inputs), ``sign`` (+1.0 bonus, -1.0 penalty),
    ``input_fields`` (names of the ``_AcceptedKeys`` fields they read) and
    ``_value(td) -> (*B, 1)``.
    """

    @dataclasses.dataclass
    class _AcceptedKeys:
        reward: NestedKey = "reward"
        term: NestedKey = "reward_term"

    sign: float = 1.0
    input_fields: tuple[str, ...] = ()

    def __init__(self) -> None:
        self.tensor_keys = self._AcceptedKeys()
        super().__init__(in_keys=self._in_keys_from_tensor_keys(), out_keys=self._out_keys_from_tensor_keys())

    # --- keys ---------------------------------------------------------------------
    def _in_keys_from_tensor_keys(self) -> list[NestedKey]:
        return [unravel_key(getattr(self.tensor_keys, f)) for f in self.input_fields]

    def _out_keys_from_tensor_keys(self) -> list[NestedKey]:
        return [unravel_key(self.tensor_keys.term), unravel_key(self.tensor_keys.reward)]

    def set_keys(self, **kwargs: NestedKey) -> RewardTerm:
        """Remap tensordict keys, e.g. ``set_keys(term=("logs", "r_prox"))``; ``None`` restores the default.

        Raises :class:`FalconInputError` for a name that is not a field of ``_AcceptedKeys``.
        """
        fields = {f.name: f.default for f in dataclasses.fields(self._AcceptedKeys)}
        for name, value in kwargs.items():
            if name not in fields:
                raise FalconInputError(
                    f"{type(self).__name__}.set_keys: unknown key name {name!r}; accepted: {sorted(fields)}",
                    field=name,
                )
            setattr(self.tensor_keys, name, fields[name] if value is None else value)
        self.in_keys = self._in_keys_from_tensor_keys()
        self.out_keys = self._out_keys_from_tensor_keys()
        container = self.container
        if container is not None and hasattr(container, "empty_cache"):
            container.empty_cache()  # specs depend on the keys: drop the cached ones
        return self

    # --- the term -----------------------------------------------------------------
    def _value(self, td: TensorDictBase) -> torch.Tensor:  # pragma: no cover - abstract
        raise TypeError(f"{type(self).__name__} must define _value")

    def _write_term(self, td: TensorDictBase) -> TensorDictBase:
        reward_key = self.tensor_keys.reward
        reward = td.get(reward_key, None)
        value = self._value(td)
        if reward is None:
            reward = torch.zeros_like(value)
        value = value.to(reward.dtype)
        td.set(self.tensor_keys.term, value)
        td.set(reward_key, reward + self.sign * value)
        return td

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._write_term(next_tensordict)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Offline use (replay buffer, hand-made data): the inputs are read at the root of ``tensordict``."""
        return self._write_term(tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        # _call does not run on reset, yet the term is an observation entry: write zeros.
        device = tensordict_reset.device
        if device is None:
            leaf = next(iter(tensordict_reset.values(True, True)), None)
            device = leaf.device if leaf is not None else None
        zeros = torch.zeros(
            (*tensordict_reset.batch_size, 1), dtype=torch.get_default_dtype(), device=device
        )
        tensordict_reset.set(self.tensor_keys.term, zeros)
        return tensordict_reset

    # --- specs --------------------------------------------------------------------
    def transform_observation_spec(self, observation_spec: TensorSpec) -> TensorSpec:
        key = unravel_key(self.tensor_keys.term)
        spec = Unbounded(
            shape=(*observation_spec.shape, 1), dtype=torch.get_default_dtype(), device=observation_spec.device
        )
        if isinstance(key, tuple):
            node = observation_spec
            for part in key[:-1]:
                if part not in node.keys():
                    node[part] = Composite(shape=observation_spec.shape, device=observation_spec.device)
                node = node[part]
            node[key[-1]] = spec
        else:
            observation_spec[key] = spec
        return observation_spec

    def transform_reward_spec(self, reward_spec: TensorSpec) -> TensorSpec:
        # The summed reward can take any value once a term is added: an env's
        # Bounded reward spec (e.g. all zeros) would no longer hold.
        key = unravel_key(self.tensor_keys.reward)
        if isinstance(reward_spec, Composite) and key in reward_spec.keys(True, True):
            leaf = reward_spec[key]
            if not isinstance(leaf, Unbounded):
                reward_spec[key] = Unbounded(shape=leaf.shape, dtype=leaf.dtype, device=leaf.device)
        return reward_spec

"""Checkpoint files below trainer and evaluation: their formats, the policy-only checkpoint, exact weight loading.

Two formats share the ``.pt`` suffix, both read with ``torch.load(...,
weights_only=True)``:

- ``falcon-policy/1`` (``policy_UUUUUU.pt``, ``policy_final.pt``): the policy
  network only (trunk, actor head, critic head), its variant, the sensors it
  reads (``env.sensors``; a file without them is a depth policy, as every one
  before the lidar was) and a ``meta`` dict, enough to rebuild the policy for
  evaluation without any auxiliary head; and the action type it outputs
  (``env.action``: ``discrete`` for a file without one);
- ``falcon-full/1`` (``full_UUUUUU.pt``, written by :mod:`falcon.trainer.checkpoint`):
  everything a training run needs to continue; its ``policy`` entry is a
  policy checkpoint, so evaluation reads either kind.

:func:`load_state_dict_exactly` loads weights that must fit exactly and, when
they do not, names the first tensor that does not fit and both shapes in one
:class:`~falcon.errors.FalconInputError` line (torch's own error is a
multi-line list that starts with "Error(s) in loading state_dict").
"""

from __future__ import annotations

import dataclasses
import os
import re
from pathlib import Path

import torch
from torch import nn

from falcon import keys
from falcon.atomic import torch_save as atomic_torch_save
from falcon.errors import FalconInputError

POLICY_FORMAT = "falcon-policy/1"
FULL_FORMAT = "falcon-full/1"
#: the file of the policy saved after update U: ``policy_UUUUUU.pt`` (its group 1 is U); also ``policy_final.pt``
POLICY_FILE = re.compile(r"^policy_(\d{6,})\.pt$")


def policy_file_name(update: int | str) -> str:
    """``policy_000050.pt`` for update 50, ``policy_final.pt`` for ``"final"``."""
    return f"policy_{update:06d}.pt" if isinstance(update, int) else f"policy_{update}.pt"


def read_checkpoint(path: str | os.PathLike, accepted: tuple[str, ...], what: str) -> dict:
    """The payload of a checkpoint file whose ``format`` is one of ``accepted`` (``weights_only=True``).

    A missing, unreadable (truncated, garbage) or foreign file raises one
    :class:`FalconInputError` line naming the file.
    """
    path = Path(path)
    if not path.is_file():
        raise FalconInputError(f"no such {what} checkpoint file", path=path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # a foreign or corrupt file: say which and why, in one line
        reason = (str(err).strip().splitlines() or ["no message"])[0]
        raise FalconInputError(f"cannot read as a {what} checkpoint ({type(err).__name__}: {reason})", path=path) from None
    fmt = payload.get("format") if isinstance(payload, dict) else None
    if fmt not in accepted:
        raise FalconInputError(f"format {fmt!r}; accepted: {list(accepted)}", path=path, field="format")
    return payload


def first_mismatch(expected: dict, given: dict) -> str | None:
    """Where the state dict ``given`` does not fit ``expected`` (names and shapes), in words; None when it fits."""
    problems = []
    for name, tensor in expected.items():
        if name not in given:
            problems.append(f"tensor {name!r} {tuple(tensor.shape)} of this network is not in the checkpoint")
        elif tuple(given[name].shape) != tuple(tensor.shape):
            problems.append(f"tensor {name!r} is {tuple(given[name].shape)} in the checkpoint but "
                            f"{tuple(tensor.shape)} in this network")
    problems += [f"tensor {name!r} {tuple(given[name].shape)} of the checkpoint is not in this network"
                 for name in given if name not in expected]
    if not problems:
        return None
    return problems[0] + (f" (and {len(problems) - 1} more)" if len(problems) > 1 else "")


def load_state_dict_exactly(module: nn.Module, state: dict, *, path: str | os.PathLike | None, field: str,
                            hint: str = "a checkpoint of another model shape?") -> None:
    """``module.load_state_dict(state, strict=True)``; a misfit raises one line naming the first tensor and both shapes."""
    problem = first_mismatch(module.state_dict(), state)
    if problem is not None:
        raise FalconInputError(f"{problem} ({hint})", path=path, field=field)
    module.load_state_dict(state, strict=True)


# --- policy checkpoints -----------------------------------------------------------------
def policy_payload(net, meta: dict | None = None) -> dict:
    """The policy-only checkpoint content of a :class:`~falcon.modules.actor_critic.PolicyModules`."""
    return {
        "format": POLICY_FORMAT,
        "variant": dataclasses.asdict(net.variant),
        "sensors": list(net.sensors),
        "action": net.action,
        "network": {k: v.detach().cpu() for k, v in net.state_dict().items()},
        "meta": dict(meta or {}),
    }


def save_policy_checkpoint(path: str | os.PathLike, net, meta: dict | None = None) -> Path:
    """Writes the policy (trunk + actor + critic, no aux heads) atomically to ``path``."""
    return atomic_torch_save(policy_payload(net, meta), path)


def load_policy_checkpoint(path: str | os.PathLike) -> dict:
    """Reads a policy checkpoint (or the policy part of a full one) with ``weights_only=True``.

    Returns a dict with ``variant`` (PolicyVariant fields), ``network`` (state
    dict of trunk / actor_head / critic_head) and ``meta``.
    """
    payload = read_checkpoint(path, (POLICY_FORMAT, FULL_FORMAT), "policy")
    if payload["format"] == FULL_FORMAT:
        payload = payload.get("policy")
    if not isinstance(payload, dict) or not {"variant", "network"} <= set(payload):
        raise FalconInputError("holds no policy (expected the entries 'variant' and 'network')", path=path,
                               field="policy")
    return payload


def checkpoint_sensors(payload: dict) -> list[str]:
    """The sensors a policy checkpoint's network reads (``[depth]`` for files from before the lidar)."""
    return list(payload.get("sensors", [keys.DEPTH]))


def check_sensors(payload: dict, sensors, *, path: str | os.PathLike | None, field: str = "sensors") -> None:
    """One :class:`FalconInputError` line when the checkpoint's sensors are not ``sensors`` (the env's or the network's)."""
    stored, given = checkpoint_sensors(payload), list(sensors)
    if set(stored) != set(given):
        raise FalconInputError(f"the policy reads the sensors {stored} but this env gives {given}; run it with "
                               f"env.sensors=[{', '.join(stored)}]", path=path, field=field)


def checkpoint_action(payload: dict) -> str:
    """The action type a policy checkpoint outputs (``discrete`` for files from before velocity control)."""
    return str(payload.get("action", "discrete"))


def check_action(payload: dict, action: str, *, path: str | os.PathLike | None, field: str = "action") -> None:
    """One :class:`FalconInputError` line when the checkpoint's action type is not ``action`` (the env's or network's)."""
    stored = checkpoint_action(payload)
    if stored != action:
        raise FalconInputError(f"the policy outputs {stored} actions but this env takes {action} ones; run it with "
                               f"env.action={stored}", path=path, field=field)


def build_policy_from_checkpoint(path: str | os.PathLike, observation_spec, action_spec):
    """A :class:`~falcon.modules.actor_critic.PolicyModules` sized by the env's specs, weights from ``path``.

    The variant stored in the checkpoint is used, so evaluation needs only the
    file and the env. Raises :class:`FalconInputError` naming the sensors when
    the env's are not the policy's (``env.sensors``) or its action type not the
    env's (``env.action``), else the first tensor
    that does not fit (another model, or another ``env.resolution``).
    """
    from falcon.modules.actor_critic import build_policy, spec_action, spec_sensors
    from falcon.modules.variants import PolicyVariant

    payload = load_policy_checkpoint(path)
    check_sensors(payload, spec_sensors(observation_spec), path=path)
    check_action(payload, spec_action(action_spec), path=path)
    net = build_policy(observation_spec, action_spec, PolicyVariant(**payload["variant"]))
    problem = first_mismatch(net.state_dict(), payload["network"])
    if problem is not None:
        raise FalconInputError(f"weights do not fit the env's specs: {problem}", path=path, field="network")
    net.load_state_dict(payload["network"], strict=True)
    return net

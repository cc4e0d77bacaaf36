"""Policy-only and full training checkpoints, written atomically; resume and init-from.

Two kinds of file live in ``RUN_DIR/checkpoints/``:

- ``policy_UUUUUU.pt`` (and ``policy_final.pt``): the policy network only
  (trunk, actor head, critic head) plus its variant, loadable for evaluation
  with ``torch.load(..., weights_only=True)`` and without any auxiliary head;
- ``full_UUUUUU.pt``: everything a run needs to continue exactly: the policy,
  the auxiliary heads, the optimizer, the RNG states of python / numpy / torch
  and the counters (updates, frames, episodes, the env seed of the segment).

``UUUUUU`` is the number of PPO updates done. Every file is written to a
temporary name in the same folder and moved into place with ``os.replace``, so
a process killed mid-write never leaves a truncated checkpoint behind.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import random
import re
from pathlib import Path

import numpy as np
import torch
from torch import nn

from falcon.errors import FalconInputError

log = logging.getLogger(__name__)

POLICY_FORMAT = "falcon-policy/1"
from falcon.atomic import torch_save as atomic_torch_save  # noqa: E402

FULL_FORMAT = "falcon-full/1"
_FULL_RE = re.compile(r"^full_(\d{6,})\.pt$")



def _load(path: str | os.PathLike, expected_format: str, what: str) -> dict:
    path = Path(path)
    if not path.is_file():
        raise FalconInputError(f"no such {what} checkpoint file", path=path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # a foreign or corrupt file: say which and why, in one line
        raise FalconInputError(f"cannot read as a {what} checkpoint ({type(err).__name__}: {err})", path=path) from None
    fmt = payload.get("format") if isinstance(payload, dict) else None
    accepted = (expected_format, FULL_FORMAT) if expected_format == POLICY_FORMAT else (expected_format,)
    if fmt not in accepted:
        raise FalconInputError(f"format {fmt!r}; accepted: {list(accepted)}", path=path, field="format")
    return payload


# --- policy checkpoints -----------------------------------------------------------------
def policy_payload(net, meta: dict | None = None) -> dict:
    """The policy-only checkpoint content of a :class:`~falcon.modules.actor_critic.PolicyModules`."""
    return {
        "format": POLICY_FORMAT,
        "variant": dataclasses.asdict(net.variant),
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
    payload = _load(path, POLICY_FORMAT, "policy")
    if payload["format"] == FULL_FORMAT:
        payload = payload["policy"]
    return payload


def build_policy_from_checkpoint(path: str | os.PathLike, observation_spec, action_spec):
    """A :class:`~falcon.modules.actor_critic.PolicyModules` sized by the env's specs, weights from ``path``.

    The variant stored in the checkpoint is used, so evaluation needs only the
    file and the env. Raises :class:`FalconInputError` if the weights do not fit.
    """
    from falcon.modules.actor_critic import build_policy
    from falcon.modules.variants import PolicyVariant

    payload = load_policy_checkpoint(path)
    net = build_policy(observation_spec, action_spec, PolicyVariant(**payload["variant"]))
    try:
        net.load_state_dict(payload["network"], strict=True)
    except RuntimeError as err:
        first = str(err).strip().splitlines()[0]
        raise FalconInputError(f"weights do not fit the env's specs: {first}", path=path, field="network") from None
    return net


def init_policy_from(net, path: str | os.PathLike, reset_critic: bool = True) -> dict:
    """Loads pretrained weights into ``net`` non-strictly (PointNav pretraining -> SocialNav).

    Tensors whose name or shape does not match are skipped; with
    ``reset_critic`` the critic head keeps its fresh initialisation (the
    release resets the critic when fine-tuning, SPEC §7). Returns the lists
    ``loaded``, ``skipped`` (name: reason) and ``missing``.
    """
    source = load_policy_checkpoint(path)["network"]
    target = net.state_dict()
    loaded, skipped = [], {}
    state = {}
    for name, tensor in source.items():
        if reset_critic and name.startswith("critic_head."):
            skipped[name] = "critic reset"
        elif name not in target:
            skipped[name] = "not in this network"
        elif tuple(target[name].shape) != tuple(tensor.shape):
            skipped[name] = f"shape {tuple(tensor.shape)} != {tuple(target[name].shape)}"
        else:
            state[name] = tensor
            loaded.append(name)
    net.load_state_dict(state, strict=False)
    missing = [name for name in target if name not in state]
    log.info("initialised the policy from %s: %d tensors loaded, %d skipped, %d kept fresh",
             path, len(loaded), len(skipped), len(missing))
    for name, reason in skipped.items():
        log.debug("  skipped %s (%s)", name, reason)
    return {"loaded": loaded, "skipped": skipped, "missing": missing}


# --- RNG states -------------------------------------------------------------------------
def capture_rng_state() -> dict:
    """The python, numpy (global) and torch RNG states, as ``weights_only``-loadable types."""
    kind, keys_, pos, has_gauss, cached = np.random.get_state()
    state = {
        "python": random.getstate(),
        "numpy": {"kind": kind, "keys": torch.from_numpy(keys_.astype(np.int64)), "pos": int(pos),
                  "has_gauss": int(has_gauss), "cached_gaussian": float(cached)},
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["torch_cuda"] = torch.cuda.get_rng_state_all()
    return state


def restore_rng_state(state: dict) -> None:
    """Inverse of :func:`capture_rng_state`."""
    version, internal, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))
    n = state["numpy"]
    np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached_gaussian"]))
    torch.set_rng_state(state["torch"])
    if "torch_cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["torch_cuda"])


# --- full checkpoints -------------------------------------------------------------------
def save_full_checkpoint(path: str | os.PathLike, *, net, aux_heads: nn.Module | None, optimizer: torch.optim.Optimizer,
                         counters: dict, config: dict | None = None, meta: dict | None = None) -> Path:
    """Writes everything needed to continue the run exactly (see the module docstring)."""
    payload = {
        "format": FULL_FORMAT,
        "policy": policy_payload(net, meta),
        "aux_heads": {k: v.detach().cpu() for k, v in aux_heads.state_dict().items()} if aux_heads is not None else {},
        "optimizer": optimizer.state_dict(),
        "rng": capture_rng_state(),
        "counters": dict(counters),
        "config": config or {},
    }
    return atomic_torch_save(payload, path)


def load_full_checkpoint(path: str | os.PathLike) -> dict:
    """Reads a full checkpoint with ``weights_only=True``."""
    return _load(path, FULL_FORMAT, "full")


def restore_full_checkpoint(payload: dict, *, net, aux_heads: nn.Module | None, optimizer: torch.optim.Optimizer) -> dict:
    """Loads weights, optimizer and RNG states from a full checkpoint; returns its counters."""
    net.load_state_dict(payload["policy"]["network"], strict=True)
    if aux_heads is not None:
        aux_heads.load_state_dict(payload["aux_heads"], strict=True)
    optimizer.load_state_dict(payload["optimizer"])
    restore_rng_state(payload["rng"])
    return dict(payload["counters"])


class CheckpointDir:
    """The ``checkpoints/`` folder of a run: numbered files, pruning, latest lookup.

    Args:
        root: the folder (created on first save).
        keep_full: how many full checkpoints to keep (older ones are deleted; policy files are all kept).
    """

    def __init__(self, root: str | os.PathLike, keep_full: int = 2):
        if keep_full < 1:
            raise FalconInputError(f"must be >= 1, got {keep_full}", field="trainer.keep_full_checkpoints")
        self.root = Path(root)
        self.keep_full = keep_full

    def policy_path(self, update: int | str) -> Path:
        return self.root / (f"policy_{update:06d}.pt" if isinstance(update, int) else f"policy_{update}.pt")

    def full_path(self, update: int) -> Path:
        return self.root / f"full_{update:06d}.pt"

    def full_checkpoints(self) -> list[tuple[int, Path]]:
        """``(update, path)`` of every full checkpoint, oldest first."""
        if not self.root.is_dir():
            return []
        found = [(int(m.group(1)), p) for p in self.root.iterdir() if (m := _FULL_RE.match(p.name))]
        return sorted(found)

    def latest_full(self) -> Path | None:
        found = self.full_checkpoints()
        return found[-1][1] if found else None

    def prune(self) -> None:
        """Deletes all but the newest ``keep_full`` full checkpoints."""
        for _, path in self.full_checkpoints()[: -self.keep_full]:
            path.unlink(missing_ok=True)

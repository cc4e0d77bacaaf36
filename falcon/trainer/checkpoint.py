"""Full training checkpoints (resume) and init-from, written atomically; the run's ``checkpoints/`` folder.

Two kinds of file live in ``RUN_DIR/checkpoints/``:

- ``policy_UUUUUU.pt`` (and ``policy_final.pt``): the policy network only, in
  the format of :mod:`falcon.checkpoints` (which evaluation reads too);
- ``full_UUUUUU.pt``: everything a run needs to continue exactly: the policy,
  the auxiliary heads, the optimizer, the RNG states of python / numpy / torch,
  the counters (updates, frames, episodes, the env seed of the segment) and the
  run's resolved config (a resumed run is checked against it, see
  :mod:`falcon.trainer.resume`).

``UUUUUU`` is the number of PPO updates done. Every file is written to a
temporary name in the same folder and moved into place with ``os.replace``, so
a process killed mid-write never leaves a truncated checkpoint behind.
"""

from __future__ import annotations

import logging
import os
import random
import re
from pathlib import Path

import numpy as np
import torch
from torch import nn

from falcon import pretrained
from falcon.atomic import torch_save as atomic_torch_save
from falcon.checkpoints import (FULL_FORMAT, check_action, check_sensors, first_mismatch, load_policy_checkpoint,
                                load_state_dict_exactly, policy_file_name, policy_payload, read_checkpoint)
from falcon.errors import FalconInputError

log = logging.getLogger(__name__)

_FULL_RE = re.compile(r"^full_(\d{6,})\.pt$")
_FULL_ENTRIES = ("policy", "aux_heads", "optimizer", "rng", "counters")
MIN_KEEP_FULL = 2  # full checkpoints kept at least: a corrupt newest one falls back to the one before


def start_checkpoint(cfg) -> str | Path | None:
    """The policy checkpoint ``cfg.init_from`` names (a path or a shipped ``pretrained:`` start), or None.

    ``pretrained:auto`` gives the shipped start of the run's model and
    ``env.resolution``, or None when there is none.
    """
    if not pretrained.is_pretrained(cfg.init_from):
        return cfg.init_from
    return pretrained.resolve(cfg.init_from, cfg.model.variant, cfg.env.resolution, cfg.model.overrides)[1]


def scratch_reason(cfg) -> str:
    """Why a run with this ``init_from`` starts from scratch, as a clause for the log line ("" when not asked for a start)."""
    if not pretrained.is_pretrained(cfg.init_from):
        return ""
    return (f": no shipped start is {pretrained.describe(cfg.model.variant, cfg.env.resolution, cfg.model.overrides)} "
            f"(shipped: {', '.join(pretrained.names()) or 'none'})")


def init_policy_from(net, path: str | os.PathLike, reset_critic: bool = True) -> dict:
    """Loads pretrained weights into ``net`` (PointNav pretraining -> SocialNav).

    The checkpoint must read the network's sensors (``env.sensors``), output its
    action type (``env.action``) and
    every tensor the two share by name must have the same shape, else one
    :class:`FalconInputError` names the first that differs and both shapes (a
    checkpoint of another model or ``env.resolution``). Names only one side
    has are skipped (the checkpoint's) or kept fresh (the network's); with
    ``reset_critic`` the critic head keeps its fresh initialisation (the
    release resets the critic when fine-tuning, SPEC §7). Returns the lists
    ``loaded``, ``skipped`` (name: reason) and ``missing``.
    """
    payload = load_policy_checkpoint(path)
    check_sensors(payload, net.sensors, path=path, field="init_from")  # (else shared LSTM names would load silently)
    check_action(payload, net.action, path=path, field="init_from")  # (the trunk's action input differs too)
    source = payload["network"]
    target = net.state_dict()
    shared = {name: tensor for name, tensor in source.items() if name in target}
    problem = first_mismatch({name: target[name] for name in shared}, shared)
    if problem is not None:
        raise FalconInputError(f"{problem} (init_from needs a policy of the same model and env.resolution)",
                               path=path, field="init_from")
    loaded, skipped = [], {}
    state = {}
    for name, tensor in source.items():
        if reset_critic and name.startswith("critic_head."):
            skipped[name] = "critic reset"
        elif name not in target:
            skipped[name] = "not in this network"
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
    """Reads a full checkpoint with ``weights_only=True``; an unreadable or incomplete one raises :class:`FalconInputError`."""
    payload = read_checkpoint(path, (FULL_FORMAT,), "full")
    missing = [name for name in _FULL_ENTRIES if name not in payload]
    if missing:
        raise FalconInputError(f"an incomplete full checkpoint: no {missing}", path=path)
    return payload


def restore_full_checkpoint(payload: dict, *, net, aux_heads: nn.Module | None, optimizer: torch.optim.Optimizer,
                            path: str | os.PathLike | None = None) -> dict:
    """Loads weights, optimizer and RNG states from a full checkpoint (read from ``path``); returns its counters.

    The optimizer keeps the hyper-parameters it was built with (the config's,
    equal to the saved ones unless ``resume_allow_changes`` let them differ)
    and takes its state (moments, step counts) from the checkpoint. Weights
    that do not fit raise one :class:`FalconInputError` naming the first
    tensor and both shapes.
    """
    load_state_dict_exactly(net, payload["policy"]["network"], path=path, field="policy")
    if aux_heads is not None:
        load_state_dict_exactly(aux_heads, payload["aux_heads"], path=path, field="aux_heads",
                                hint="a run with other aux heads or aux sizes?")
    built = [{k: v for k, v in group.items() if k != "params"} for group in optimizer.param_groups]
    try:
        optimizer.load_state_dict(payload["optimizer"])
    except ValueError as err:  # torch names the mismatch in a sentence of its own
        raise FalconInputError(f"the optimizer state does not fit: {err}", path=path, field="optimizer") from None
    for group, settings in zip(optimizer.param_groups, built, strict=True):
        group.update(settings)  # lr, eps, ... as built from the config (an allowed change takes effect); moments as saved
    restore_rng_state(payload["rng"])
    return dict(payload["counters"])


class CheckpointDir:
    """The ``checkpoints/`` folder of a run: numbered files, pruning, latest lookup.

    Args:
        root: the folder (created on first save).
        keep_full: how many full checkpoints to keep, at least :data:`MIN_KEEP_FULL` (older ones are deleted;
            policy files are all kept).
    """

    def __init__(self, root: str | os.PathLike, keep_full: int = MIN_KEEP_FULL):
        if keep_full < MIN_KEEP_FULL:
            raise FalconInputError(f"must be >= {MIN_KEEP_FULL} (a corrupt newest checkpoint falls back to the one "
                                   f"before), got {keep_full}", field="trainer.keep_full_checkpoints")
        self.root = Path(root)
        self.keep_full = keep_full

    def policy_path(self, update: int | str) -> Path:
        return self.root / policy_file_name(update)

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

"""What ``resume=true`` continues from: the newest readable full checkpoint, checked against the config given.

A full checkpoint stores the run's resolved config. A resumed run must
compute what the saved run would have computed, so every key that changes the
computation (seed, env, reward, model, aux, PPO, collector layout) must match
the saved one; :data:`RESUME_FREE_KEYS` lists those that may change (labels,
start-of-run options, the frame budget, checkpoint cadence, end-of-run
validation, logging, debug streams, where and how fast the run executes).
Anything else may change only when listed in ``resume_allow_changes`` (a key,
or a whole section such as ``env``); otherwise the run stops before any work
with one line listing each differing key, saved → given.

A newest full checkpoint that cannot be read (truncated, garbage) is passed
over for the one before it, with one WARNING line; when none can be read the
run stops with one :class:`~falcon.errors.FalconInputError` line.
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

from falcon.errors import FalconInputError
from falcon.trainer.checkpoint import CheckpointDir, load_full_checkpoint
from falcon.trainer.config import TrainConfig

log = logging.getLogger(__name__)

#: config keys (or sections) a resumed run may change freely: they do not change what the updates compute
RESUME_FREE_KEYS = (
    "name", "label", "table_row",  # labels of the run
    "resume", "resume_allow_changes", "init_from", "reset_critic",  # used when a run starts, not when it resumes
    "trainer.total_frames", "trainer.checkpoint_every", "trainer.keep_full_checkpoints",  # budget and cadence
    "trainer.validation",  # end-of-training scoring
    "trainer.device", "trainer.num_threads", "trainer.reuse_freed_memory", "trainer.free_memory_slack_mib",  # where, how fast
    "env.renderer_threads",  # the images do not depend on the thread count
    "env.renderer_backend",  # gl and embree give the same images (tests/test_depth_backend_auto.py), auto picks one
    "env.episode_cache_mib",  # when fields are computed, not what they are
    "collector.worker_threads", "collector.ray_address", "collector.ray_num_cpus", "collector.cpus_per_worker",
    "collector.max_worker_restarts",
    "logger", "viz",
)


def flatten(tree: dict, prefix: str = "") -> dict:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}`` (dict-valued fields such as ``model.overrides`` are walked too)."""
    out = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):  # (an empty one holds no key)
            out.update(flatten(value, f"{name}."))
        else:
            out[name] = list(value) if isinstance(value, tuple) else value
    return out


def _covered(key: str, prefixes) -> bool:
    return any(key == p or key.startswith(p + ".") for p in prefixes)


def config_differences(saved: dict, given: dict, allowed=()) -> dict[str, tuple]:
    """``{key: (saved, given)}`` for every key that differs and is neither free nor in ``allowed``.

    A schema field the saved config lacks (added since it was written) does
    not differ when given at its default: a new field's default keeps the old
    computation.
    """
    a, b = flatten(saved), flatten(given)
    defaults = flatten(dataclasses.asdict(TrainConfig()))
    missing = "(not set)"
    out = {}
    for key in sorted(set(a) | set(b)):
        old, new = a.get(key, missing), b.get(key, missing)
        if old == new or _covered(key, RESUME_FREE_KEYS + tuple(allowed)):
            continue
        if key not in a and key in defaults and new == defaults[key]:
            continue
        out[key] = (old, new)
    return out


def check_resumed_config(saved: dict, given: dict, allowed, path: Path) -> None:
    """Raises one :class:`FalconInputError` line when the given config changes the computation of the saved run."""
    if not saved:
        log.warning("%s holds no saved config (an older checkpoint): the config given cannot be checked against it", path)
        return
    diff = config_differences(saved, given, allowed)
    if diff:
        listed = ", ".join(f"{key} {old!r} → {new!r}" for key, (old, new) in diff.items())
        keys = ",".join(diff)
        raise FalconInputError(
            f"the config differs from the run's saved config (saved → given): {listed}; resume with the saved "
            f"values, or accept the change deliberately with resume_allow_changes=[{keys}]", path=path, field="resume")


def newest_readable_full(checkpoints: CheckpointDir) -> tuple[Path, dict] | None:
    """``(path, payload)`` of the newest full checkpoint that can be read; None when there is none at all."""
    found = checkpoints.full_checkpoints()
    unreadable: list[str] = []
    for _, path in reversed(found):
        try:
            payload = load_full_checkpoint(path)
        except FalconInputError as err:
            unreadable.append(str(err))
            continue
        if unreadable:
            log.warning("resume: passing over %d unreadable newer full checkpoint(s) (%s); resuming from %s",
                        len(unreadable), "; ".join(unreadable), path.name)
        return path, payload
    if unreadable:
        raise FalconInputError(f"resume=true but no full checkpoint here can be read ({'; '.join(unreadable)}); "
                               "start a new run (resume=false, another hydra.run.dir)", path=checkpoints.root,
                               field="resume")
    return None

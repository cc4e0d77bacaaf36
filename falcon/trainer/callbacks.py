"""Per-batch callbacks: the hook that debug streams (``viz=...``) plug into.

The trainer calls every callback once per collected batch, before the update::

    callback(batch, info)

``batch`` is the ``(B, T)`` tensordict the collector returned (observations,
privileged keys, reward terms, actions, values; read it, do not modify it) and
``info`` a dict with ``update`` (updates done so far), ``frames`` (frames
collected so far, this batch included), ``run_dir`` (``Path``) and
``trainer`` (the :class:`~falcon.trainer.ppo_loop.PPOTrainer`, e.g. for its
``net`` or ``aux_heads``). A callback object with a ``close()`` method has it
called once when training ends.

``viz.name`` picks a stream from :data:`VIZ_FACTORIES`: the name maps to
``"module:function"``, imported on use; ``function(options: dict, run_dir: Path)``
returns the callback.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from tensordict import TensorDictBase

from falcon.errors import FalconInputError

BatchCallback = Callable[[TensorDictBase, dict], Any]

#: ``viz.name`` -> ``"module:function"`` building the stream's callback (``None``: no stream)
VIZ_FACTORIES: dict[str, str | None] = {
    "none": None,
    "rerun": "falcon.viz.rerun_callback:make_rerun_stream",
}


def make_viz_callback(name: str, options: dict, run_dir: Path) -> BatchCallback | None:
    """The callback of the debug stream ``name`` (None for ``none``)."""
    if name not in VIZ_FACTORIES:
        raise FalconInputError(f"unknown stream {name!r}; accepted: {' | '.join(VIZ_FACTORIES)}", field="viz.name")
    target = VIZ_FACTORIES[name]
    if target is None:
        return None
    module, _, function = target.partition(":")
    return getattr(importlib.import_module(module), function)(dict(options), Path(run_dir))


def close_callbacks(callbacks: list[BatchCallback]) -> None:
    """Calls ``close()`` on every callback that has one."""
    for callback in callbacks:
        close = getattr(callback, "close", None)
        if callable(close):
            close()

"""One INFO line when numba compiles the simulator's kernels, so a cold cache's wait is not silent.

The kernels are ``@njit(cache=True)``: the first run after an install (or after
their source changes) compiles them, and later runs load them from numba's cache
(``__pycache__`` next to the sources, or ``$NUMBA_CACHE_DIR``). Measured on 2
shared cores, a one-env simulator's construction and first step: 17 s and 24 s
(two runs) with an empty ``NUMBA_CACHE_DIR``, 0.25 s warm. Numba fires its
``"numba:compile"`` event only when it compiles, after a cache miss, so a
listener on it tells a cold cache from a warm one exactly and costs nothing
when the cache is warm: no file probing, no eager compiling at import.
"""

from __future__ import annotations

import logging

from numba.core import event

log = logging.getLogger(__name__)

_PACKAGE = "falcon."  # kernels whose compilation is announced (numba's own helpers compile too)
MESSAGE = ("compiling the simulator's numba kernels (first run after install or an update, "
           "~20-30 s on 2 cores; cached afterwards)")


class _FirstCompile(event.Listener):
    """Logs :data:`MESSAGE` when the first kernel of the package starts compiling in this process."""

    def __init__(self):
        self.announced = False

    def on_start(self, ev: event.Event) -> None:
        if self.announced:
            return
        func = getattr(ev.data["dispatcher"], "py_func", None)
        if getattr(func, "__module__", "").startswith(_PACKAGE):
            self.announced = True
            log.info(MESSAGE)

    def on_end(self, ev: event.Event) -> None:
        pass


_listener: _FirstCompile | None = None


def announce_kernel_compilation() -> None:
    """Log :data:`MESSAGE` once, before the first of this package's kernels compiles (idempotent)."""
    global _listener
    if _listener is None:
        _listener = _FirstCompile()
        event.register("numba:compile", _listener)

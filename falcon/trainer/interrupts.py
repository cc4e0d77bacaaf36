"""Ctrl-C (SIGINT) and SIGTERM during training: the run stops after the current update, with a full checkpoint.

The first signal lets the update in progress finish (collection, GAE, PPO
epochs, its log row): the state is then the consistent state after N updates,
which the trainer writes as a full checkpoint before it stops
(:class:`TrainingInterrupted`; ``falcon-train`` exits 130 for SIGINT, 143 for
SIGTERM). ``resume=true`` continues from it exactly like from any full
checkpoint: the envs restart at update N, re-seeded from ``(seed, N)`` as at a
segment boundary, so a run interrupted at update N and resumed always computes
the same updates (they differ from those of a run never interrupted, whose
envs were not reset at N). A signal arriving after training, during the final
validation, stops at once: the final checkpoints are written by then.

A second signal stops at once, without a new checkpoint (the newest full
checkpoint on disk stays, ``resume=true`` continues from it); a third one
ends the process by the signal's default action.

Collection worker processes ignore both signals (:func:`ignore_in_worker`):
the Ctrl-C of a terminal reaches the whole process group, and the trainer
still needs its workers to finish the update before it shuts them down.
"""

from __future__ import annotations

import logging
import multiprocessing
import signal
import threading
from pathlib import Path

log = logging.getLogger(__name__)

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class TrainingInterrupted(Exception):
    """Training stopped on a signal; ``checkpoint`` is the full checkpoint written at ``update`` (None: none written)."""

    def __init__(self, signum: int, update: int, frames: int, checkpoint: Path | None):
        self.signum, self.update, self.frames, self.checkpoint = signum, update, frames, checkpoint
        self.exit_code = 128 + signum  # the shell's convention for a process ended by a signal
        written = (f"wrote the full checkpoint {checkpoint}" if checkpoint is not None
                   else "stopped at once, no new checkpoint (resume=true continues from the newest one on disk)")
        super().__init__(f"{signal.Signals(signum).name} at update {update} ({frames} frames): {written}")


class StopNow(BaseException):
    """Raised by a second signal wherever the trainer is (a BaseException, like KeyboardInterrupt: no ``except Exception`` holds it)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class InterruptGuard:
    """Within ``with``: the first SIGINT / SIGTERM sets :attr:`signum`; the next raises :class:`StopNow`.

    With :attr:`immediate` set the first signal raises at once too. Outside the
    main thread (where Python cannot take signals) the guard does nothing.
    """

    def __init__(self):
        self.signum: int | None = None
        self.immediate = False
        self._previous: dict[int, object] = {}

    def __enter__(self) -> InterruptGuard:
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._handle) for s in SIGNALS}
        return self

    def __exit__(self, *exc) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        self._previous = {}

    def _handle(self, signum: int, frame) -> None:
        if self.signum is None and not self.immediate:
            self.signum = signum
            log.warning("%s: training stops after the current update and writes a full checkpoint "
                        "(send it again to stop at once)", signal.Signals(signum).name)
            return
        self.signum = signum
        for s in SIGNALS:  # a further signal ends the process by its default action
            signal.signal(s, signal.SIG_DFL)
        raise StopNow(signum)


def ignore_in_worker() -> None:
    """In a collection worker process: ignore SIGINT and SIGTERM (the trainer finishes the update, then stops it)."""
    if multiprocessing.parent_process() is not None and threading.current_thread() is threading.main_thread():
        for s in SIGNALS:
            signal.signal(s, signal.SIG_IGN)

"""glibc's malloc, set to keep freed memory for reuse (``trainer.reuse_freed_memory``).

A PPO update allocates and frees the same large activations again and again
(falcon_mini at 64² depth: 64 MB stem maps, a minibatch of 1,024 frames).
glibc serves every block over its mmap threshold with a fresh ``mmap`` and
returns it with ``munmap`` on free, so each allocation page-faults its memory
back in, zeroed by the kernel: about 1 M minor page faults per update here,
and 16 % of the update's time (4.6 → 3.9 s, same process, same batch). With
mmap off for new blocks and the heap's top trimmed only past 2 GiB, freed blocks
go back to malloc's free lists and the next update reuses them: the process
keeps its footprint instead of handing it back between minibatches. Nothing
computed changes.

Off by default (the allocator's behaviour is the user's choice): in the
20-minute memory benchmark (tiny model, ~990 updates) RSS grew by 261 MiB with
it on and by 234 MiB with it off, so the growth seen there is not this
setting's. Turn it on for speed runs (``trainer.reuse_freed_memory=true``; the
training benchmark's rows do).

Only glibc has these knobs (``mallopt``); elsewhere (macOS, musl) nothing is
changed and :func:`reuse_freed_memory` says so by returning ``False``.
"""

from __future__ import annotations

import ctypes
import logging
import sys

log = logging.getLogger(__name__)

#: glibc's mallopt parameter numbers (malloc.h)
M_TRIM_THRESHOLD = -1
M_MMAP_MAX = -4
#: free memory kept at the top of the heap before glibc returns it to the kernel (mallopt takes an int)
TRIM_THRESHOLD_BYTES = 2**31 - 1

_applied = False


def _glibc_mallopt():
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None)
        mallopt = libc.mallopt
        is_glibc = hasattr(libc, "gnu_get_libc_version")  # musl's mallopt is a no-op stub
    except (OSError, AttributeError):
        return None
    if not is_glibc:
        return None
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return mallopt


def reuse_freed_memory() -> bool:
    """Sets this process's glibc malloc to reuse freed blocks (no mmap per large block); returns whether it could.

    Idempotent; affects allocations made from now on. Call it in each process
    that trains or collects (the trainer does, and so does each collection worker).
    """
    global _applied
    if _applied:
        return True
    mallopt = _glibc_mallopt()
    if mallopt is None:
        log.info("not glibc: the allocator keeps its own policy (trainer.reuse_freed_memory has no effect here)")
        return False
    if mallopt(M_MMAP_MAX, 0) != 1 or mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES) != 1:
        log.warning("glibc refused the malloc settings: freed memory is returned to the kernel as before")
        return False
    _applied = True
    return True

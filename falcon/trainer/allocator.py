"""glibc's malloc, set to keep freed memory for reuse (``trainer.reuse_freed_memory``).

A PPO update allocates and frees the same large activations again and again
(falcon_mini at 64² depth: 64 MB stem maps, a minibatch of 1,024 frames).
glibc serves every block over its mmap threshold with a fresh ``mmap`` and
returns it with ``munmap`` on free, so each allocation page-faults its memory
back in, zeroed by the kernel. With mmap off for new blocks and the heap's top
trimmed only past 2 GiB, freed blocks go back to malloc's free lists and the
next update reuses them: the process keeps its footprint instead of handing it
back between minibatches. Nothing computed changes. On against off:
BENCHMARKS.md "Speed paths", the row ``trainer.reuse_freed_memory`` (CPU time
and page faults of a training-sized pass), and "Memory over a training run"
(whole runs, each combination with the memory cap of ``memory_cap.py``).

Off by default (the allocator's behaviour is the user's choice; the heap's
fragmentation over a long run is bounded either way by ``memory_cap.py``).
Turn it on for speed runs (``trainer.reuse_freed_memory=true``; the training
benchmark's rows do).

Only glibc has these knobs (``mallopt``); elsewhere (macOS, musl) nothing is
changed and :func:`reuse_freed_memory` says so by returning ``False``.

Also here: :func:`return_free_memory` (glibc ``malloc_trim``: hands the free
pages malloc holds back to the kernel) and :func:`malloc_in_use_mib` (glibc
``mallinfo2``: bytes in live blocks), which ``memory_cap.py`` and the memory
benchmark use to tell heap growth (free blocks kept) from live growth (a leak).
"""

from __future__ import annotations

import ctypes
import functools
import logging
import sys

log = logging.getLogger(__name__)

#: glibc's mallopt parameter numbers (malloc.h)
M_TRIM_THRESHOLD = -1
M_MMAP_MAX = -4
#: free memory kept at the top of the heap before glibc returns it to the kernel (mallopt takes an int)
TRIM_THRESHOLD_BYTES = 2**31 - 1

_applied = False


class _Mallinfo2(ctypes.Structure):
    """glibc's ``struct mallinfo2`` (malloc.h, glibc >= 2.33): every field a size_t."""

    _fields_ = [(name, ctypes.c_size_t) for name in
                ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks",
                 "keepcost")]


@functools.cache
def _glibc():
    """This process's C library if it is glibc (signatures declared), else None (musl's mallopt is a no-op stub)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None)
    except OSError:
        return None
    if not (hasattr(libc, "gnu_get_libc_version") and hasattr(libc, "mallopt")):
        return None
    libc.mallopt.argtypes, libc.mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    libc.malloc_trim.argtypes, libc.malloc_trim.restype = (ctypes.c_size_t,), ctypes.c_int
    if hasattr(libc, "mallinfo2"):  # glibc >= 2.33
        libc.mallinfo2.argtypes, libc.mallinfo2.restype = (), _Mallinfo2
    return libc


def _glibc_mallopt():
    libc = _glibc()
    return None if libc is None else libc.mallopt


def return_free_memory() -> bool:
    """glibc ``malloc_trim(0)``: the whole free pages of every malloc arena go back to the kernel; returns whether it ran.

    Live blocks are untouched (nothing computed changes); pages malloc reuses
    later are faulted back in, zero-filled, on first touch.
    """
    libc = _glibc()
    if libc is None:
        return False
    libc.malloc_trim(0)
    return True


def malloc_in_use_mib() -> float | None:
    """MiB in malloc's live blocks, heap and mmap (glibc ``mallinfo2``); None without glibc >= 2.33.

    Flat while RSS grows means malloc keeps free memory (fragmentation), not a leak.
    """
    libc = _glibc()
    if libc is None or not hasattr(libc, "mallinfo2"):
        return None
    info = libc.mallinfo2()
    return (info.uordblks + info.hblkhd) / 2**20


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

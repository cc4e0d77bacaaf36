"""Keeps a long run's resident memory flat (``trainer.free_memory_slack_mib``).

An update allocates and frees tensors whose sizes vary from update to update
(e.g. the aux heads' length-grouped episode segments), so glibc's
heap fragments: the memory in live blocks stays flat while the free blocks
malloc keeps between them grow, and RSS with them. That is not a leak, but on
a machine running for days it is memory the run holds and does not use.

:class:`FreeMemoryCap` measures the process's RSS after its second update (the
warm footprint: every buffer of a collection and an update touched once) and,
after each later update, if RSS exceeds that footprint by more than the slack,
returns malloc's free pages to the kernel (``malloc_trim``; the pages malloc
reuses later are faulted back in). So RSS stays within the slack of the warm
footprint. On against off, each with and without ``trainer.reuse_freed_memory``
(which keeps freed blocks, the other way): BENCHMARKS.md "Memory over a
training run" (RSS growth, live bytes, trims, CPU time and page faults per
update). If RSS is still over the line right after a trim, the memory is
live (a growing buffer, a leak): the cap says so once, in a warning with the
numbers, and takes the new RSS as its footprint, so that it does not trim
after every update.

Linux with glibc only (RSS from ``/proc``, ``malloc_trim``); elsewhere the cap
is off and says so once.
"""

from __future__ import annotations

import logging
import os

from falcon.trainer.allocator import return_free_memory

log = logging.getLogger(__name__)

#: updates completed before the footprint is measured (the first one builds lazy state and caches)
WARM_UPDATES = 2


def rss_mib() -> float | None:
    """Resident set size of this process in MiB (``/proc/self/statm``); None where there is no /proc."""
    try:
        with open("/proc/self/statm") as f:
            resident_pages = int(f.read().split()[1])
    except (OSError, IndexError, ValueError):
        return None
    return resident_pages * os.sysconf("SC_PAGE_SIZE") / 2**20


class FreeMemoryCap:
    """After each update: returns malloc's free pages once RSS passes the warm footprint plus ``slack_mib``.

    Args:
        slack_mib: how far RSS may grow over the warm footprint before the free
            pages go back; None turns the cap off (RSS is still reported).
        warm_updates: updates after which the footprint is measured.
    """

    def __init__(self, slack_mib: float | None, warm_updates: int = WARM_UPDATES):
        self.slack_mib = slack_mib
        self.warm_updates = warm_updates
        self.updates = 0
        self.footprint_mib: float | None = None
        self.trims = 0
        self.returned_mib = 0.0
        self._live_growth_warned = False

    def after_update(self) -> dict[str, float]:
        """Call once per update; returns the scalars to log (``memory/rss_mib``, ``memory/trims``, ...)."""
        self.updates += 1
        rss = rss_mib()
        if rss is None:
            if self.slack_mib is not None:
                log.info("no /proc here: trainer.free_memory_slack_mib has no effect (RSS cannot be read)")
                self.slack_mib = None
            return {}
        if self.updates == self.warm_updates:
            self.footprint_mib = rss
        elif (self.slack_mib is not None and self.footprint_mib is not None
              and rss > self.footprint_mib + self.slack_mib):
            self._trim(rss)
            rss = rss_mib()
        scalars = {"memory/rss_mib": rss, "memory/trims": float(self.trims),
                   "memory/returned_mib": self.returned_mib}
        if self.footprint_mib is not None:
            scalars["memory/footprint_mib"] = self.footprint_mib
        return scalars

    def _trim(self, rss_before: float) -> None:
        if not return_free_memory():
            log.info("not glibc: trainer.free_memory_slack_mib has no effect here (no malloc_trim)")
            self.slack_mib = None
            return
        self.trims += 1
        rss_after = rss_mib()
        self.returned_mib += rss_before - rss_after
        if rss_after > self.footprint_mib + self.slack_mib:
            if not self._live_growth_warned:
                log.warning(
                    "resident memory is %.0f MiB after returning malloc's free pages, %.0f MiB over the warm "
                    "footprint of %.0f MiB (update %d): this memory is live, not free (a growing buffer or a "
                    "leak); the footprint is raised to it", rss_after, rss_after - self.footprint_mib,
                    self.footprint_mib, self.updates)
                self._live_growth_warned = True
            self.footprint_mib = rss_after

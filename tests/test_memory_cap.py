"""trainer.free_memory_slack_mib: malloc's free pages go back to the kernel once RSS passes the warm footprint."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from falcon.trainer.allocator import (
    _glibc_mallopt,
    malloc_in_use_mib,
    return_free_memory,
)
from falcon.trainer.memory_cap import FreeMemoryCap, rss_mib

GLIBC = _glibc_mallopt() is not None

#: in a fresh process (the malloc settings are process-wide): malloc keeps freed blocks resident
#: (reuse_freed_memory), so a freed 256 MB tensor stays in RSS until the cap returns it
SCRIPT = """
import json, logging, sys, torch
from falcon.trainer.allocator import malloc_in_use_mib, reuse_freed_memory
from falcon.trainer.memory_cap import FreeMemoryCap, rss_mib
logging.basicConfig(level=logging.WARNING, stream=sys.stderr)
assert reuse_freed_memory()
slack = None if sys.argv[1] == "off" else 64.0
cap = FreeMemoryCap(slack, warm_updates=1)
torch.ones(2**20).sum()
steps = [cap.after_update()]  # update 1: the footprint
small = torch.ones(2**22)  # 16 MB kept: under the slack
steps.append(cap.after_update())
torch.ones(2**26).sum()  # 256 MB touched and freed: malloc keeps it resident
steps.append(cap.after_update())
kept = torch.ones(2**26)  # 256 MB live: no trim can return it
steps.append(cap.after_update())
steps.append(cap.after_update())
print(json.dumps({"steps": steps, "footprint": cap.footprint_mib, "live": malloc_in_use_mib()}))
"""


def _run(mode: str) -> tuple[dict, str]:
    out = subprocess.run([sys.executable, "-c", SCRIPT, mode], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1]), out.stderr


@pytest.mark.skipif(not GLIBC, reason="malloc_trim exists in glibc only")
def test_free_pages_go_back_once_rss_passes_the_slack_and_live_growth_is_reported():
    result, stderr = _run("on")
    warm, under, freed, live, after = result["steps"]
    assert warm["memory/trims"] == 0 and "memory/footprint_mib" in warm
    assert under["memory/trims"] == 0  # 16 MB over the footprint: within the slack
    assert freed["memory/trims"] == 1 and freed["memory/returned_mib"] > 200  # the freed 256 MB went back
    assert freed["memory/rss_mib"] < warm["memory/footprint_mib"] + 64
    assert live["memory/trims"] == 2  # over the line again: trimmed, but the 256 MB are live
    assert "this memory is live" in stderr and stderr.count("this memory is live") == 1
    assert result["footprint"] > warm["memory/footprint_mib"] + 200  # raised to the live size ...
    assert after["memory/trims"] == 2  # ... so the next update does not trim again
    assert result["live"] > 256  # mallinfo2 sees the live tensor


@pytest.mark.skipif(not GLIBC, reason="malloc_trim exists in glibc only")
def test_off_reports_rss_and_never_trims():
    result, _ = _run("off")
    steps = result["steps"]
    assert all(s["memory/trims"] == 0 for s in steps)
    assert steps[2]["memory/rss_mib"] > steps[0]["memory/rss_mib"] + 200  # the freed 256 MB stayed resident


def test_rss_and_live_bytes_are_read_where_the_system_has_them():
    if sys.platform.startswith("linux"):
        assert rss_mib() > 10
    if GLIBC:
        assert malloc_in_use_mib() > 0 and return_free_memory()
    else:
        assert return_free_memory() is False
        assert FreeMemoryCap(64.0, warm_updates=1).after_update().get("memory/trims", 0) == 0

"""trainer.reuse_freed_memory: glibc keeps freed large blocks for reuse instead of page-faulting them back in."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from falcon.trainer.allocator import _glibc_mallopt, reuse_freed_memory

GLIBC = _glibc_mallopt() is not None

#: allocates and frees a 64 MB tensor (the size of a falcon_mini stem map) 20 times; prints the minor page faults
SCRIPT = """
import json, resource, sys, torch
from falcon.trainer.allocator import reuse_freed_memory
applied = reuse_freed_memory() if sys.argv[1] == "reuse" else False
for _ in range(10):  # warm-up: the heap grows to its steady size (the first blocks are faulted in either way)
    torch.ones(2**24).sum()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):
    torch.ones(2**24).sum()  # 64 MB, freed at the end of the statement
print(json.dumps({"applied": applied, "faults": resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before}))
"""


def _faults(mode: str) -> dict:
    out = subprocess.run([sys.executable, "-c", SCRIPT, mode], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not GLIBC, reason="the malloc settings exist in glibc only")
def test_freed_blocks_are_reused_instead_of_faulted_back_in():
    default, reused = _faults("default"), _faults("reuse")
    assert reused["applied"] and not default["applied"]
    assert default["faults"] > 20 * 10_000  # each 64 MB block comes back from the kernel: ~16 k pages each
    assert reused["faults"] < default["faults"] / 20


@pytest.mark.skipif(GLIBC, reason="checks the answer on a system without glibc")
def test_without_glibc_nothing_is_changed_and_it_says_so():
    assert reuse_freed_memory() is False


def test_the_workers_get_the_setting(tmp_path):
    from trainer_helpers import tiny_config
    from worker_envs import make_pid_env

    from falcon.trainer.build import build_training
    from falcon.trainer.collection.workers import worker_env_factories

    cfg = tiny_config("alloc", num_envs=2)
    cfg.collector.backend, cfg.collector.num_workers = "multiprocess", 2
    parts = build_training(cfg, make_pid_env)
    assert not cfg.trainer.reuse_freed_memory  # off by default
    cfg.trainer.reuse_freed_memory = True
    assert all(f.reuse_freed_memory for f in worker_env_factories(cfg, parts, make_pid_env))
    cfg.trainer.reuse_freed_memory = False
    assert not any(f.reuse_freed_memory for f in worker_env_factories(cfg, parts, make_pid_env))

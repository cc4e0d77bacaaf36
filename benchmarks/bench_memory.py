"""Memory stays flat: resident memory (RSS) over a training run, for the two allocator settings that act on it.

The authors' users reported RAM growing from 150 to 250 GB a day. This runs
the real trainer (Falcon config: SPM heads, SocialNav reward, 6 humans,
B = 16, ``tiny`` at 64² so that many updates, collector restarts and
checkpoints fit in the time) for 20 minutes (quick: ~1 minute), samples RSS,
malloc's bytes in live blocks, the process's CPU time and its minor page
faults after every update, and reports them after the first update (start,
the baseline), at the end, the RSS growth rate fitted over the second half,
and the median CPU time and page faults per update.

Four runs, side by side in four processes over the same minutes (so machine
drift hits all alike): the two settings that pull in opposite directions,
each on and off — ``trainer.free_memory_slack_mib`` (64 or null: the cap
that returns malloc's free pages to the kernel, ``falcon/trainer/memory_cap.py``)
and ``trainer.reuse_freed_memory`` (glibc keeps freed blocks for reuse,
``falcon/trainer/allocator.py``). Live bytes flat while RSS grows means
malloc keeps free memory (fragmentation); live bytes growing would be a leak.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

from benchmarks.common import table

FULL_SECONDS, QUICK_SECONDS = 20 * 60, 60
#: (row label, trainer.free_memory_slack_mib, trainer.reuse_freed_memory); the first is the default configuration
RUNS = (("default: cap 64 MiB, reuse off", 64.0, False), ("cap off, reuse off", None, False),
        ("cap 64 MiB, reuse on", 64.0, True), ("cap off, reuse on", None, True))


class _Sampler:
    """Per-batch callback: records (seconds, RSS, malloc live MiB, CPU seconds, minor faults); ends the run in time."""

    def __init__(self, seconds: float):
        self.seconds = seconds
        self.t0 = time.perf_counter()
        self.samples: list[tuple[float, float, float, float, float]] = []

    def __call__(self, batch, info) -> None:
        from falcon.trainer.allocator import malloc_in_use_mib
        from falcon.trainer.memory_cap import rss_mib

        live = malloc_in_use_mib()
        self.samples.append((time.perf_counter() - self.t0, rss_mib(), float("nan") if live is None else live,
                             time.process_time(), float(resource.getrusage(resource.RUSAGE_SELF).ru_minflt)))
        if self.samples[-1][0] >= self.seconds:
            info["trainer"].request_stop()  # this update is the last


def child(seconds: float, slack: float | None, reuse: bool) -> dict:
    """One run in this process; returns its samples and counters."""
    from benchmarks.bench_training import BASE
    from benchmarks.common import compose_train_config
    from falcon.trainer.memory_cap import rss_mib
    from falcon.trainer.ppo_loop import PPOTrainer

    # the training benchmark's Falcon config (three SPM heads), tiny at 64², one torch thread
    cfg = compose_train_config(BASE + ["model=tiny", "env.resolution=64", "trainer.num_threads=1",
                                       "trainer.rollout_length=32", f"trainer.total_frames={10**9}"])
    cfg.trainer.reuse_freed_memory = reuse
    cfg.trainer.checkpoint_every = 5  # many collector restarts and checkpoint writes
    cfg.trainer.free_memory_slack_mib = slack
    before_build = rss_mib()
    sampler = _Sampler(seconds)
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = PPOTrainer(cfg, run_dir, callbacks=[sampler])
        summary = trainer.train()
    return {"samples": sampler.samples, "updates": summary["updates"], "frames": summary["frames"],
            "before_build": before_build, "trims": trainer.memory_cap.trims,
            "returned": trainer.memory_cap.returned_mib}


def _row(label: str, r: dict) -> list:
    t, rss, live, cpu, faults = (np.array(x) for x in zip(*r["samples"], strict=True))
    i0 = min(1, len(rss) - 1)
    half = t >= t[-1] / 2
    # a fitted rate from a handful of samples is noise; quick runs give too few
    slope = f"{np.polyfit(t[half], rss[half], 1)[0] * 3600:+.1f}" if half.sum() >= 8 else "n/a (< 8 samples)"
    # per update: between consecutive samples (one collection + one update each), after the first
    per_update = [f"{np.median(np.diff(x[i0:])):{fmt}}" if len(x) > i0 + 1 else "n/a"
                  for x, fmt in ((t, ".2f"), (cpu, ".2f"), (faults, ",.0f"))]
    return [label, f"{t[-1] / 60:.1f}", r["updates"], f"{r['before_build']:.0f}", f"{rss[i0]:.0f}", f"{rss[-1]:.0f}",
            f"{rss.max():.0f}", f"{rss[-1] - rss[i0]:+.0f}", slope, f"{live[i0]:.0f} → {live[-1]:.0f}",
            f"{r['trims']} ({r['returned']:.0f} MiB)", *per_update]


def run(quick: bool) -> str:
    seconds = QUICK_SECONDS if quick else FULL_SECONDS
    load_start = os.getloadavg()[0]
    procs = [subprocess.Popen([sys.executable, "-m", "benchmarks.bench_memory", "--child", str(seconds),
                               "null" if slack is None else str(slack), str(reuse).lower()],
                              stdout=subprocess.PIPE, text=True)
             for _, slack, reuse in RUNS]
    results = []
    for (label, *_), proc in zip(RUNS, procs, strict=True):
        out, _ = proc.communicate()
        if proc.returncode != 0:
            raise RuntimeError(f"memory benchmark run '{label}' failed (exit {proc.returncode})")
        results.append(json.loads(out.strip().splitlines()[-1]))
    load_end = os.getloadavg()[0]
    head = ["run", "minutes", "updates", "RSS before build MiB", "RSS start MiB (baseline)", "RSS end MiB",
            "peak MiB", "end - start MiB", "growth MiB/h (2nd half)", "malloc live MiB start → end",
            "trims (returned)", "s / update", "CPU s / update", "minor page faults / update"]
    rows = [_row(label, r) for (label, *_), r in zip(RUNS, results, strict=True)]
    return "\n".join([
        "## Memory over a training run: the memory cap and malloc's reuse of freed blocks",
        "",
        ("Falcon config with the tiny model at 64², B = 16, 6 humans, rollout 32, a checkpoint (and collector "
         "restart) every 5 updates, CSV logging; the four combinations of `trainer.free_memory_slack_mib` (64 or "
         "null) and `trainer.reuse_freed_memory` side by side in four processes over the same "
         f"{seconds / 60:.0f} minutes. RSS, malloc's live bytes (mallinfo2), CPU time and minor page faults sampled "
         "after each update; per-update figures are medians over the updates after the first. Start = after the "
         "first update. Target: flat (growth near 0 MiB/h). Machine load (1-minute load average, `uptime`): "
         f"{load_start:.1f} at the start, {load_end:.1f} at the end, on {os.cpu_count()} cores (wall seconds per "
         "update include waiting for the CPU; CPU seconds do not)."),
        "",
        table(head, rows),
    ])


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "--child":
        slack_arg = None if sys.argv[3] == "null" else float(sys.argv[3])
        print(json.dumps(child(float(sys.argv[2]), slack_arg, sys.argv[4] == "true")))
    else:
        sys.exit("run through python -m benchmarks.run_all --only memory")

"""Memory stays flat: resident memory (RSS) over a long training run.

The authors' users reported RAM growing from 150 to 250 GB a day. This runs
the real trainer (Falcon config: SPM heads, SocialNav reward, 6 humans,
B = 16, ``tiny`` at 64² so that many updates, collector restarts and
checkpoints fit in the time) for 20 minutes (quick: ~1 minute), samples RSS
after every update and reports it after the first update (start, the
baseline), at the end, and the growth rate fitted over the second half.
"""

from __future__ import annotations

import tempfile
import time

import numpy as np

from benchmarks.common import table

FULL_SECONDS, QUICK_SECONDS = 20 * 60, 60


def rss_mib() -> float:
    """Resident set size of this process, MiB (from /proc/self/status)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("VmRSS missing from /proc/self/status")


class _Sampler:
    """Per-batch callback: records (seconds, RSS) and ends the run once ``seconds`` have passed."""

    def __init__(self, seconds: float):
        self.seconds = seconds
        self.t0 = time.perf_counter()
        self.samples: list[tuple[float, float]] = []

    def __call__(self, batch, info) -> None:
        self.samples.append((time.perf_counter() - self.t0, rss_mib()))
        if self.samples[-1][0] >= self.seconds:
            info["trainer"].request_stop()  # this update is the last


def run(quick: bool) -> str:
    from benchmarks.bench_training import _train_cfg
    from falcon.trainer.ppo_loop import PPOTrainer

    seconds = QUICK_SECONDS if quick else FULL_SECONDS
    cfg = _train_cfg("tiny", 64, rollout=32, updates=10**6)
    cfg.trainer.checkpoint_every = 5  # many collector restarts and checkpoint writes
    before_build = rss_mib()
    sampler = _Sampler(seconds)
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = PPOTrainer(cfg, run_dir, callbacks=[sampler])
        summary = trainer.train()
    t, rss = (np.array(x) for x in zip(*sampler.samples, strict=True))
    start, end = rss[min(1, len(rss) - 1)], rss[-1]
    half = t >= t[-1] / 2
    # a fitted rate from a handful of samples is noise; quick runs give too few
    slope = f"{np.polyfit(t[half], rss[half], 1)[0] * 3600:+.1f}" if half.sum() >= 8 else "n/a (< 8 samples)"
    rows = [[f"{t[-1] / 60:.1f}", summary["updates"], summary["frames"], f"{before_build:.0f}", f"{start:.0f}",
             f"{end:.0f}", f"{rss.max():.0f}", f"{end - start:+.0f}", slope]]
    head = ["minutes", "updates", "frames", "RSS before build MiB", "RSS start MiB (baseline)", "RSS end MiB",
            "peak MiB", "end - start MiB", "growth MiB/h (2nd half)"]
    return "\n".join([
        "## Memory over a long training run",
        "",
        f"Falcon config with the tiny model at 64², B = 16, 6 humans, rollout 32, a checkpoint (and collector "
        f"restart) every 5 updates, CSV logging; RSS sampled after each update ({len(rss)} samples). "
        "Start = after the first update. Target: flat (growth near 0 MiB/h).",
        "",
        table(head, rows),
    ])

"""Collection workers' ray-casting threads: each worker's share of the cores against every core each.

With ``collector=multiprocess`` and a null ``env.renderer_threads``, each of
the K workers' renderers casts rays on ``cores / K`` threads
(:func:`falcon.trainer.collection.workers.worker_renderer_threads`) instead of
on every core, so K renderers do not oversubscribe the machine. Off is
``env.renderer_threads`` set to the core count (every worker's renderer on
every core). Measured on a heavier simulator step (the quickstart config with
6 humans per episode, B = 8, 2 workers of 4 sub-envs), the two settings
alternating run by run (share, all, share, all), medians over each run's
updates after a warm-up update.

Two figures per setting: wall-clock collection frames/s, and the workers'
CPU seconds per 1,000 frames (``/proc/<pid>/stat``, summed over the worker
processes). On a machine shared with other jobs the wall clock favours more
threads (they win a larger share of the cores from the other jobs), while
the CPU time counts the work and what oversubscription adds to it.
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time

import torch

from benchmarks.bench_scale import WORKERS, _config, warm_dataset_cache
from benchmarks.common import table
from falcon.sim.camera.depth import available_cores


def _workers_cpu_seconds(trainer) -> float:
    """User + system CPU seconds of the collection's worker processes so far."""
    total = 0
    for proc in trainer.collection.collector.procs:
        with open(f"/proc/{proc.pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        total += int(fields[11]) + int(fields[12])  # utime, stime (fields 14 and 15 of stat(5))
    return total / os.sysconf("SC_CLK_TCK")


def measure(renderer_threads: int | None, updates: int) -> dict[str, float]:
    """Median collection frames/s and workers' CPU seconds per 1,000 frames over ``updates`` updates."""
    from falcon.trainer.ppo_loop import PPOTrainer

    cfg = _config(True, updates)
    cfg.collector.backend, cfg.collector.num_workers = "multiprocess", WORKERS
    cfg.env.renderer_threads = renderer_threads
    frames = cfg.env.num_envs * cfg.trainer.rollout_length
    fps, cpu = [], []
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = PPOTrainer(cfg, run_dir)
        try:
            trainer.train_step()  # warm-up: workers start, numba compiles, caches fill
            for _ in range(updates):
                before = _workers_cpu_seconds(trainer)
                row = trainer.train_step()
                cpu.append(1000 * (_workers_cpu_seconds(trainer) - before) / frames)
                fps.append(row["fps/collect"])
        finally:
            trainer._close_collector()
            trainer.logger.close()
    return {"fps": statistics.median(fps), "cpu": statistics.median(cpu)}


def run(quick: bool) -> str:
    updates, rounds = (2, 1) if quick else (4, 2)
    torch.set_num_threads(1)
    cores = available_cores()
    warm_dataset_cache(True)
    load_start = os.getloadavg()[0]
    t0 = time.perf_counter()
    results: dict[str, list[dict]] = {"share": [], "all": []}
    for _ in range(rounds):
        for setting, threads in (("share", None), ("all", cores)):
            results[setting].append(measure(threads, updates))
    minutes, load_end = (time.perf_counter() - t0) / 60, os.getloadavg()[0]
    med = {k: {m: statistics.median(r[m] for r in v) for m in ("fps", "cpu")} for k, v in results.items()}
    rows = []
    for setting, label in (("share", f"share: {max(1, cores // WORKERS)} each (null, the default)"),
                           ("all", f"every core: {cores} each (off)")):
        m = med[setting]
        rows.append([label, f"{m['fps']:.0f}", f"{m['fps'] / med['all']['fps']:.2f}×", f"{m['cpu']:.2f}",
                     f"{med['all']['cpu'] / m['cpu']:.2f}×"])
    return "\n".join([
        "## Collection workers' renderer threads",
        "",
        (f"`collector=multiprocess`, {WORKERS} workers, quickstart config with 6 humans (tiny policy, 64², B = 8, "
         f"T = 32), 1 torch thread per process, on {cores} cores; {rounds} run(s) per setting, alternating, "
         f"medians over {updates} updates per run after a warm-up update ({minutes:.0f} minutes in all). Off = "
         f"`env.renderer_threads={cores}`. Wall-clock frames/s favour more threads on a shared machine (they take "
         "cores from the other jobs); the workers' CPU time per frame does not. 1-minute load average (`uptime`): "
         f"{load_start:.1f} at the start, {load_end:.1f} at the end."),
        "",
        table(["renderer threads per worker", "collect frames/s", "vs every core", "workers' CPU s / 1,000 frames",
               "CPU: every core / this"], rows),
    ])

"""Collection backends on this machine: one batched env vs 2 worker processes vs 2 Ray actors (frames/s).

The quickstart config (tiny policy, 64² depth, B = 8 sub-envs, T = 32, no
humans) and the same with 6 humans per episode (a heavier simulator step),
each trained through ``collector.backend=local`` (the baseline, measured in
the same run), ``multiprocess`` and ``ray`` with ``collector.num_workers=2``
(each worker steps 4 sub-envs). Steady-state numbers are medians over the
updates after a warm-up update; start-up is the trainer's construction plus
the first update (worker processes / actors, their envs, Ray's own start).
Expectation on 2 cores: the single batched env wins, since the workers and
the learner share the same two cores and every batch crosses a process
boundary; workers pay off where each gets cores of its own.
"""

from __future__ import annotations

import importlib.util
import os
import statistics
import tempfile
import time

import torch

from benchmarks.common import table

WORKERS = 2
BACKENDS = ("local", "multiprocess", "ray")


def _config(humans: bool, updates: int):
    from hydra import compose, initialize_config_dir

    from falcon.cli.train import CONF_DIR
    from falcon.trainer.config import register_configs, to_train_config

    register_configs()
    overrides = ["experiment=quickstart", "trainer.validation.episodes=0", "logger.progress_bar=false",
                 "trainer.checkpoint_every=100000"]
    if humans:
        overrides += ["env.humans=true", "reward=socialnav"]
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        cfg = to_train_config(compose("config", overrides=overrides))
    cfg.name = f"bench_scale_{'humans' if humans else 'pointnav'}"
    cfg.trainer.total_frames = cfg.env.num_envs * cfg.trainer.rollout_length * (updates + 1)
    return cfg


def warm_dataset_cache(humans: bool) -> None:
    """Builds the config's dataset once, so that no backend's start-up includes building it."""
    from falcon.envs.make_env import make_world

    make_world(_config(humans, 1).env)


def measure(backend: str, humans: bool, updates: int) -> dict[str, float]:
    """Start-up seconds and median per-update frames/s (total and collection) of one backend."""
    from falcon.trainer.ppo_loop import PPOTrainer

    cfg = _config(humans, updates)
    cfg.collector.backend = backend
    cfg.collector.num_workers = 1 if backend == "local" else WORKERS
    with tempfile.TemporaryDirectory() as run_dir:
        t0 = time.perf_counter()
        trainer = PPOTrainer(cfg, run_dir)
        try:
            trainer.train_step()  # warm-up: workers start, numba compiles, caches fill
            startup = time.perf_counter() - t0
            rows = [trainer.train_step() for _ in range(updates)]
        finally:
            trainer._close_collector()
            trainer.logger.close()
    return {"startup_s": startup, "fps": statistics.median(r["fps/total"] for r in rows),
            "collect_fps": statistics.median(r["fps/collect"] for r in rows),
            "sync_s": statistics.median(r["time/weight_sync_s"] for r in rows)}


def run(quick: bool) -> str:
    updates = 2 if quick else 8
    torch.set_num_threads(1)
    backends = [b for b in BACKENDS if b != "ray" or importlib.util.find_spec("ray") is not None]
    rows, findings = [], []
    load_start = os.getloadavg()[0]
    for humans in (False, True):
        label = "6 humans" if humans else "no humans (quickstart)"
        warm_dataset_cache(humans)
        results = {b: measure(b, humans, updates) for b in backends}
        base = results["local"]["fps"]
        for backend, r in results.items():
            rows.append([label, backend, 1 if backend == "local" else WORKERS, f"{r['fps']:.0f}",
                         f"{r['collect_fps']:.0f}", f"{r['fps'] / base:.2f}x", f"{1000 * r['sync_s']:.1f}",
                         f"{r['startup_s']:.1f}"])
        ratios = ", ".join(f"{b} {results[b]['fps'] / base:.2f}x" for b in backends if b != "local")
        best = max(backends, key=lambda b: results[b]["fps"])
        findings.append(f"{label}: local {base:.0f} frames/s; {ratios} (fastest: {best})")
    head = ["config", "collector.backend", "workers", "train frames/s", "collect frames/s", "vs local",
            "weight sync ms", "start-up + 1st update s"]
    intro = (f"Quickstart config (tiny policy, 64² depth, B = 8, T = 32; 1 torch thread per process) and the same "
             f"with 6 humans per episode; medians over {updates} updates after a warm-up update. `vs local` is "
             "against the single batched env measured in the same run. Workers step B / 2 = 4 sub-envs each with "
             "a CPU copy of the policy; the learner stays in the trainer's process. Start-up: trainer construction "
             "plus the first update (worker processes or actors, their envs, and Ray's own start for `ray`).")
    lines = ["## Collection backends (local vs multi-process vs Ray)", "", intro, "", table(head, rows), ""]
    if "ray" not in backends:
        lines += ["Ray rows skipped: ray is not installed (pip install 'falcon-socialnav[ray]').", ""]
    loads = (load_start, os.getloadavg()[0])
    lines += [f"Measured on {os.cpu_count()} cores: " + "; ".join(findings) + ".", ""]
    if max(loads) > (os.cpu_count() or 1):
        caveat = (f"Caveat: other jobs shared the machine (1-minute load average {loads[0]:.1f} at the start, "
                  f"{loads[1]:.1f} at the end, on {os.cpu_count()} cores), so a backend running more processes also "
                  "won a larger share of the CPU; rerun on an idle machine before reading gains into the worker rows.")
        lines += [caveat, ""]
    lines.append(
        "Which to use: with as many cores as the learner and one simulator need (a laptop, this 2-core box), "
        "`collector=local`: workers share those cores with the learner, every batch crosses a process boundary, "
        "and each worker adds its own start-up. `collector=multiprocess collector.num_workers=K` when K more "
        "cores are free on the machine (the heavier the simulator step, e.g. with humans, the more it gains); "
        "`collector=ray` when the workers should run on other machines of a Ray cluster.")
    return "\n".join(lines)

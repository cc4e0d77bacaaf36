"""GPU learner: training frames/s with ``trainer.device=cuda`` vs the CPU, the simulator on CPU workers.

The Falcon ablation config (SPM heads, SocialNav reward, 6 humans per
episode), B = 16 sub-envs, for the paper's networks (``falcon_mini`` at 64²
and ``falcon`` at 128² depth). Each row trains the same config on
``trainer.device=cpu`` (the baseline, measured in the same run) and
``trainer.device=cuda`` (policy, GAE and PPO update on the GPU; the env and
its renderer stay on the CPU); the full run adds ``collector=multiprocess``
workers feeding the GPU learner where the machine has the cores. Medians of
per-update frames/s after a warm-up update.

On a machine whose torch sees no CUDA device the benchmark is skipped and
says so. Run it alone with ``python -m benchmarks.bench_gpu [--quick]`` or
through ``python -m benchmarks.run_all --only gpu``.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile

import torch

from benchmarks.common import table

TITLE = "## GPU learner (trainer.device=cuda)"
NUM_ENVS = 16
HUMANS = 6
QUICK_CASES = (("falcon_mini", 64),)
CASES = (("falcon_mini", 64), ("falcon", 128))


def _threads() -> int:
    """Torch threads of the learner: a quarter of the cores (the renderer's threads need the rest), 1 to 8."""
    return max(1, min(8, (os.cpu_count() or 1) // 4))


def _config(variant: str, resolution: int, updates: int, rollout: int):
    from hydra import compose, initialize_config_dir

    from falcon.cli.train import CONF_DIR
    from falcon.trainer.config import register_configs, to_train_config

    register_configs()
    bins = {"edges_m2": [], "counts": [[HUMANS, HUMANS]], "max_humans": HUMANS}  # every episode: 6 humans
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        cfg = to_train_config(compose("config", overrides=[
            "experiment=ablation/falcon", f"model.variant={variant}", f"env.resolution={resolution}",
            f"env.num_envs={NUM_ENVS}", f"env.max_humans={HUMANS}", f"trainer.rollout_length={rollout}",
            "trainer.checkpoint_every=100000", "trainer.validation.episodes=0", "logger.progress_bar=false"]))
    cfg.env.extra = {"num_scenes": 2, "episodes_per_scene": 20, "sampler": {"population": bins}}
    cfg.name = f"bench_gpu_{variant}_{resolution}"
    cfg.trainer.total_frames = NUM_ENVS * rollout * (updates + 1)
    cfg.trainer.num_threads = _threads()
    return cfg


def measure(variant: str, resolution: int, device: str, updates: int, rollout: int, workers: int = 1) -> dict:
    """Median per-update frames/s and seconds of the PPO update on ``device`` (``workers`` > 1: multiprocess)."""
    from falcon.trainer.ppo_loop import PPOTrainer

    cfg = _config(variant, resolution, updates, rollout)
    cfg.trainer.device = device
    if workers > 1:
        cfg.collector.backend, cfg.collector.num_workers = "multiprocess", workers
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = PPOTrainer(cfg, run_dir)
        try:
            trainer.train_step()  # warm-up: CUDA context and kernels, numba, the env's caches
            rows = [trainer.train_step() for _ in range(updates)]
        finally:
            trainer._close_collector()
            trainer.logger.close()
    return {"fps": statistics.median(r["fps/total"] for r in rows),
            "update_s": statistics.median(r["time/update_s"] for r in rows),
            "collect_fps": statistics.median(r["fps/collect"] for r in rows)}


def skipped(reason: str) -> str:
    """The section of a machine without a usable GPU."""
    advice = "Run `python -m benchmarks.bench_gpu` on a machine with an NVIDIA GPU and a CUDA build of torch to measure it."
    return "\n".join([TITLE, "", f"Skipped: {reason}. {advice}"])


def run(quick: bool) -> str:
    if not torch.cuda.is_available():
        build = f"CUDA {torch.version.cuda}" if torch.version.cuda else "a CPU-only build"
        return skipped(f"torch {torch.__version__} ({build}) sees no CUDA device on this machine")
    cases = QUICK_CASES if quick else CASES
    updates, rollout = (2, 32) if quick else (5, 64)
    cores = os.cpu_count() or 1
    workers = 4 if not quick and cores >= 8 else 1
    rows, best = [], {}
    for variant, resolution in cases:
        cpu = measure(variant, resolution, "cpu", updates, rollout)
        runs = [("cpu", 1, cpu), ("cuda", 1, measure(variant, resolution, "cuda", updates, rollout))]
        if workers > 1:
            runs.append(("cuda", workers, measure(variant, resolution, "cuda", updates, rollout, workers)))
        for device, k, r in runs:
            backend = "local" if k == 1 else f"multiprocess x{k}"
            rows.append([variant, f"{resolution}²", device, backend, f"{r['fps']:.0f}", f"{r['collect_fps']:.0f}",
                         f"{r['update_s']:.2f}", f"{r['fps'] / cpu['fps']:.2f}x"])
            best[(variant, resolution)] = max(best.get((variant, resolution), 0.0), r["fps"] / cpu["fps"])
    head = ["variant", "depth", "trainer.device", "collector", "train frames/s", "collect frames/s", "update s",
            "vs cpu"]
    gpu = torch.cuda.get_device_name(0)
    summary = "; ".join(f"{v} {res}²: best {x:.2f}x the CPU learner" for (v, res), x in best.items())
    intro = (f"{gpu}, {cores} cores. Falcon config (3 SPM heads, SocialNav reward), B = {NUM_ENVS}, {HUMANS} humans "
             f"per episode, rollout {rollout}, 2 epochs x 2 minibatches, {_threads()} torch threads in the learner; "
             f"medians over {updates} updates after a warm-up. The env and its renderer stay on the CPU; `vs cpu` is "
             "against trainer.device=cpu measured in the same run.")
    return "\n".join([TITLE, "", intro, "", table(head, rows), "", f"Measured: {summary}."])


if __name__ == "__main__":
    print(run(quick="--quick" in sys.argv[1:]))

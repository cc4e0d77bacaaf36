"""End-to-end PPO training throughput (frames/s) and where the time goes.

The Falcon configuration (SPM heads, SocialNav reward) on the real env with
B = 16 sub-envs and 6 humans per episode, for ``tiny`` and ``falcon_mini`` at
64² and 128² and ``falcon`` at 128². Each update is timed in four parts:
env stepping, the policy forward during collection, GAE and the PPO update
(2 epochs x 2 minibatches of whole sequences). The baseline measured in the
same run is the env alone stepped with random actions: the ceiling that
training could reach if learning were free. Target (issue 6): ``falcon_mini``
at 64² >= 300 frames/s on this machine.

Rows differ in torch intra-op threads (the trainer's own renderer uses every core),
in ``model.precision`` (bf16: the depth encoder under bfloat16 autocast) and in
``collector.backend``: ``local`` steps the env and the policy in the trainer's
process; ``multiprocess`` collects with 2 worker processes (8 sub-envs each,
one torch thread each, the policy copy beside each env, each renderer on its
share of the cores), so env stepping and
the B = 8 policy forwards of the two halves run on both cores at once, and the
learner (2 threads) does the update. Every row has the precision-neutral speed
paths (dense GEMM for the last ResNet stage's 3×3 convs, the stem's max-pool in
channels-last memory with the ReLU after it, aux-head LSTMs over episode
segments grouped by length); before them, the loop gave
falcon_mini 64² fp32 109 frames/s on 1 thread and 190 on 2 (idle machine,
rollout 64, 2026-12-13).
"""

from __future__ import annotations

import contextlib
import statistics
import tempfile
import time

import torch

from benchmarks.common import table

NUM_ENVS = 16
HUMANS = 6
#: (variant, depth side, torch intra-op threads, model.precision, collector.backend); falcon_mini 64² fp32 local
#: on 1 thread is the default configuration (the same-run baseline for the faster rows below it)
CASES = (("tiny", 64, 1, "fp32", "local"), ("falcon_mini", 64, 1, "fp32", "local"),
         ("falcon_mini", 64, 2, "fp32", "local"), ("falcon_mini", 64, 2, "bf16", "local"),
         ("falcon_mini", 64, 2, "bf16", "multiprocess"), ("tiny", 128, 2, "fp32", "local"),
         ("falcon_mini", 128, 2, "fp32", "local"), ("falcon_mini", 128, 2, "bf16", "multiprocess"),
         ("falcon", 128, 2, "bf16", "multiprocess"))
QUICK_CASES = (("tiny", 64, 1, "fp32", "local"), ("falcon_mini", 64, 1, "fp32", "local"),
               ("falcon_mini", 64, 2, "bf16", "multiprocess"))
WORKERS = 2  # collector.num_workers of the multiprocess rows
TARGET = ("falcon_mini", 64, 300.0)


def _env_cfg(resolution: int):
    from falcon.envs.config import EnvConfig

    bins = {"edges_m2": [], "counts": [[HUMANS, HUMANS]], "max_humans": HUMANS}  # every episode: 6 humans
    return EnvConfig(num_envs=NUM_ENVS, resolution=resolution, humans=True, max_humans=HUMANS,
                     extra={"num_scenes": 2, "episodes_per_scene": 20, "sampler": {"population": bins}})


def _train_cfg(variant: str, resolution: int, rollout: int, updates: int, threads: int | None = 1,
               precision: str = "fp32", backend: str = "local"):
    from falcon.trainer.config import TrainConfig

    cfg = TrainConfig(name=f"bench_{variant}_{resolution}")
    cfg.env = _env_cfg(resolution)
    cfg.model.variant = variant
    cfg.model.precision = precision
    cfg.aux.heads = ["count", "position", "trajectory"]
    cfg.trainer.rollout_length = rollout
    cfg.trainer.total_frames = NUM_ENVS * rollout * updates
    cfg.trainer.checkpoint_every = 10_000
    cfg.trainer.num_threads = threads
    cfg.trainer.reuse_freed_memory = True  # (off by default; see falcon/trainer/allocator.py)
    # the interleaved trainers share this process: one's memory cap would see the others' memory as its own
    # growth and trim after its every update (the memory benchmark measures the cap, one trainer per process)
    cfg.trainer.free_memory_slack_mib = None
    cfg.trainer.validation.episodes = 0
    cfg.logger.progress_bar = False
    cfg.collector.backend = backend
    cfg.collector.num_workers = WORKERS if backend != "local" else 1
    return cfg


def env_only_fps(resolution: int, steps: int, repeats: int = 3) -> float:
    """Frames/s of the training env alone with random actions (the baseline): median of ``repeats`` blocks."""
    from falcon.envs.make_env import make_env

    env = make_env(_env_cfg(resolution), None, seed=0)
    td = env.reset()
    for _ in range(40):  # warm-up: numba compilation, the env's per-episode goal-field cache
        _, td = env.step_and_maybe_reset(env.rand_action(td))
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(steps):
            _, td = env.step_and_maybe_reset(env.rand_action(td))
        rates.append(steps * NUM_ENVS / (time.perf_counter() - t0))
    env.close()
    return statistics.median(rates)


def training_breakdowns(cases, rollout: int, updates: int) -> dict[tuple, dict[str, float]]:
    """Median per-update frames/s and time split of each case, its updates interleaved with the others'.

    Every case's trainer is built first, then each round runs one update of
    every case in turn (after one warm-up update each): a slow spell of this
    noisy machine then hits every case alike, so the rows compare.
    """
    from falcon.trainer.ppo_loop import PPOTrainer

    with contextlib.ExitStack() as stack:
        trainers = {}
        for case in cases:
            variant, resolution, threads, precision, backend = case
            run_dir = stack.enter_context(tempfile.TemporaryDirectory())
            trainers[case] = PPOTrainer(_train_cfg(variant, resolution, rollout, updates + 1, threads, precision,
                                                   backend), run_dir)
        rows: dict[tuple, list] = {case: [] for case in cases}
        try:
            for round_ in range(updates + 1):  # round 0: warm-up (first collector, allocator, lazy inits)
                for case, trainer in trainers.items():
                    torch.set_num_threads(case[2])
                    scalars = trainer.train_step()
                    if round_:
                        rows[case].append(scalars)
        finally:
            for trainer in trainers.values():
                trainer._close_collector()
                trainer.logger.close()
    keys = ("time/env_s", "time/policy_forward_s", "time/gae_s", "time/update_s", "time/weight_sync_s", "fps/total")
    return {case: {k: statistics.median(r[k] for r in rows[case]) for k in keys} for case in cases}


def run(quick: bool) -> str:
    cases = QUICK_CASES if quick else CASES
    rollout, updates, env_steps = (16, 2, 20) if quick else (128, 4, 128)
    torch.set_num_threads(1)
    baseline = {res: env_only_fps(res, env_steps) for res in sorted({c[1] for c in cases})}
    results = {}
    for group in dict.fromkeys((c[0], c[1]) for c in cases):  # the cases of one variant and depth, interleaved
        results.update(training_breakdowns([c for c in cases if c[:2] == group], rollout, updates))
    rows, target_fps = [], None
    for (variant, res, threads, precision, backend), b in results.items():
        collect = b["time/env_s"] + b["time/policy_forward_s"]
        total = collect + b["time/gae_s"] + b["time/update_s"] + b["time/weight_sync_s"]
        policy = f"{b['time/policy_forward_s']:.2f}" if backend == "local" else "(in the workers)"
        rows.append([variant, f"{res}²", backend if backend == "local" else f"{backend} x{WORKERS}", threads, precision,
                     f"{b['fps/total']:.0f}", f"{baseline[res]:.0f}", f"{collect:.2f} ({100 * collect / total:.0f}%)",
                     policy] + [f"{p:.2f} ({100 * p / total:.0f}%)"
                                for p in (b["time/gae_s"], b["time/update_s"], b["time/weight_sync_s"])])
        if (variant, res) == TARGET[:2] and b["fps/total"] > (target_fps or (0.0, ""))[0]:
            target_fps = (b["fps/total"], f"collector={backend}, {threads} learner torch thread(s), {precision}")
    head = ["variant", "depth", "collector", "learner torch threads", "encoder precision", "train frames/s",
            "env-only frames/s (baseline)", "collect s", "of which policy fwd s", "GAE s", "update s", "weight sync s"]
    lines = [
        "## Training throughput (end-to-end PPO)",
        "",
        f"Falcon config (3 SPM heads, SocialNav reward), B = {NUM_ENVS}, {HUMANS} humans per episode, "
        f"rollout {rollout} steps, 2 epochs x 2 minibatches, trainer.reuse_freed_memory=true, "
        "trainer.free_memory_slack_mib=null (several trainers share the process); "
        f"medians over {updates} updates after a warm-up, "
        "the updates of the rows of one variant and depth interleaved (one of each in turn). "
        "Seconds are per update; the baseline is the env alone with random actions (one process). "
        f"multiprocess: {WORKERS} worker processes, one torch thread and one ray-casting thread each; weight sync: "
        "the new weights sent to them after the update.",
        "",
        table(head, rows),
    ]
    if target_fps is not None:
        verdict = "meets" if target_fps[0] >= TARGET[2] else "misses"
        lines += ["", f"Target: falcon_mini at 64² >= {TARGET[2]:.0f} frames/s; best measured {target_fps[0]:.0f} "
                      f"with {target_fps[1]} ({verdict})."]
    return "\n".join(lines)

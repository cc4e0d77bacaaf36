"""End-to-end PPO training throughput as users run it, episode resets included.

Each case is the Falcon config (``experiment=ablation/falcon``: SocialNav
reward, the three SPM heads) on the ``social-proc-home`` train split as
shipped (8 scenes, 400 episodes, up to 6 humans each), B = 16, composed by
Hydra from the same overrides a user types, and runs in its own process
(``python -m benchmarks.bench_training --case N``) so that the one-core case
can be pinned to one CPU and nothing of one case warms another. In that
process, first the env alone is stepped with random actions (the ceiling
training could reach if learning were free, measured in the same run), then
the trainer runs a warm-up update and timed updates, twice: from the fresh
policy (it STOPs a quarter of the time, so episodes last a few steps and
resets dominate the env's work) and from a trained-like one (the same
network with its STOP logit lowered, so episodes last as long as a
navigating policy's). Throughput is the trainer's own ``fps/total`` per
update (collection, GAE, PPO epochs, weight sync), the median over timed updates.

The episode-reset rows time ``SocialNavSimulator.reset`` of one sub-env at a
time (as a collector resets a finished episode) over episodes drawn for the
first time and drawn again, and the simulator's construction, which prepares
every episode's goal field and humans' paths (``falcon/sim/episode_cache.py``).
"""

from __future__ import annotations

import dataclasses
import os
import statistics
import sys
import tempfile
import time

from benchmarks import heads_cost
from benchmarks.common import case_main, compose_train_config, run_cases_in_processes, table, timed_updates

NUM_ENVS = 16
TRAINED_STOP_BIAS = -5.0  # added to the STOP logit's bias: P(STOP) ~ 0.3 % a step, episodes of a navigating length
#: init_from=null: the "fresh" policy is a random one (the ablation's default, the shipped start of the model, is a
#: trained policy, whose ~50-step episodes would hide the resets of a fresh one)
BASE = ["experiment=ablation/falcon", "init_from=null", f"env.num_envs={NUM_ENVS}", "trainer.validation.episodes=0",
        "logger.progress_bar=false", "trainer.checkpoint_every=100000"]
#: (label, overrides, CPUs the process may use (None: all), target frames/s, timed updates per policy)
CASES = (
    ("tiny 64², whole machine", ["model=tiny", "env.resolution=64", "trainer.policy_lag=1",
                                 "trainer.reuse_freed_memory=true"], None, 1100.0, 4),
    ("tiny 64², whole machine, no overlap", ["model=tiny", "env.resolution=64", "trainer.policy_lag=0",
                                             "trainer.reuse_freed_memory=true"], None, None, 4),  # policy_lag off
    ("tiny 64², one core", ["model=tiny", "env.resolution=64", "trainer.num_threads=1", "env.renderer_threads=1",
                            "trainer.reuse_freed_memory=true"], 1, 600.0, 4),
    ("falcon_mini 64²", ["model=falcon_mini", "env.resolution=64", "model.precision=bf16", "trainer.policy_lag=1",
                         "trainer.reuse_freed_memory=true"], None, 450.0, 3),
    ("falcon_mini 64², 2 learner threads", ["model=falcon_mini", "env.resolution=64", "model.precision=bf16",
                                            "trainer.policy_lag=1", "trainer.num_threads=2",
                                            "trainer.reuse_freed_memory=true"], None, 450.0, 3),
    ("falcon 128²", ["model=falcon", "env.resolution=128", "model.precision=bf16", "trainer.policy_lag=1",
                     "trainer.reuse_freed_memory=true"], None, 60.0, 1),  # (~2 min an update)
    ("falcon 128², 2 learner threads", ["model=falcon", "env.resolution=128", "model.precision=bf16",
                                        "trainer.policy_lag=1", "trainer.num_threads=2",
                                        "trainer.reuse_freed_memory=true"], None, 60.0, 1),
)
QUICK_UPDATES = 1
HEADS_SHARE_TARGET = 0.40




def _env_only(cfg, steps: int) -> float:
    """Frames/s of the training env alone with random actions (resets included), median of 3 blocks."""
    from falcon.envs.make_env import make_env

    env = make_env(cfg.env, cfg.reward, seed=0)
    td = env.reset()
    for _ in range(20):  # warm-up
        _, td = env.step_and_maybe_reset(env.rand_action(td))
    rates = []
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(steps):
            _, td = env.step_and_maybe_reset(env.rand_action(td))
        rates.append(steps * NUM_ENVS / (time.perf_counter() - t0))
    env.close()
    return statistics.median(rates)


def _resets(cfg, cache_mib: float | None = None) -> dict:
    """Simulator construction (episode preparation) and one-sub-env resets, first draw and repeat draw.

    ``cache_mib`` overrides ``env.episode_cache_mib`` (0: the goal fields are computed when an episode is drawn).
    """
    import numpy as np

    from falcon.envs.make_env import make_world
    from falcon.sim.simulator import SocialNavSimulator

    env_cfg = dataclasses.replace(cfg.env, episode_order="sequential")  # the first pass meets every episode once
    if cache_mib is not None:
        env_cfg = dataclasses.replace(env_cfg, episode_cache_mib=cache_mib)
    world = make_world(env_cfg)
    t0 = time.perf_counter()
    sim = SocialNavSimulator(world, env_cfg, seed=0)
    build = time.perf_counter() - t0
    sim.reset()
    mask = np.zeros(NUM_ENVS, bool)
    times = {"first": [], "again": []}
    for key in times:
        sim.seed(0)  # (restarts the sequential order)
        for k in range(len(world.episodes)):
            mask[:] = False
            mask[k % NUM_ENVS] = True
            t = time.perf_counter()
            sim.reset(mask)
            times[key].append(time.perf_counter() - t)
    return {"episodes": len(world.episodes), "build_s": build,
            **{f"reset_{k}_ms": 1e3 * statistics.median(v) for k, v in times.items()},
            **{f"reset_{k}_p99_ms": 1e3 * float(np.percentile(v, 99)) for k, v in times.items()}}


def _train(cfg, updates: int, trained: bool) -> dict:
    import torch

    from falcon.sim.robot import STOP
    from falcon.trainer.ppo_loop import PPOTrainer

    with tempfile.TemporaryDirectory() as run_dir:
        trainer = PPOTrainer(cfg, run_dir)
        if trained:
            with torch.no_grad():
                trainer.net.actor_head.module.bias[STOP] += TRAINED_STOP_BIAS
        learner_threads = torch.get_num_threads()
        med = timed_updates(trainer, updates)
    return {"fps": med["fps/total"], "env_s": med["time/env_s"], "policy_s": med["time/policy_forward_s"],
            "update_s": med["time/update_s"], "gae_s": med["time/gae_s"], "learner_threads": learner_threads,
            "policy_lag": cfg.trainer.policy_lag,
            "episode_length": med.get("episode/num_steps", float("nan")),
            "collect_wait_s": med.get("time/collect_wait_s", float("nan"))}


def compute_ceiling(case: dict, timed: dict) -> float | None:
    """Frames/s if the case's cores ran its collection and its updates back to back with no idle time.

    Defined where each part ran on one core: the overlap (``policy_lag=1``: a one-thread collection process
    beside the learner) with a one-thread learner, or a process pinned to one CPU. ``None`` otherwise (a
    2-thread learner's or renderer's seconds are not one core's work).
    """
    one_core_each = case["cores"] == 1 or (timed["policy_lag"] == 1 and case["cores"] == 2)
    if timed["learner_threads"] != 1 or not one_core_each:
        return None
    work_s = timed["env_s"] + timed["policy_s"] + timed["gae_s"] + timed["update_s"]
    return case["cores"] * case["frames_per_update"] / work_s


def run_case(index: int, quick: bool) -> dict:
    """One case in this process (its CPUs pinned): env-only rate, resets, training fresh and trained-like."""
    label, overrides, cpus, _, updates = CASES[index]
    if cpus is not None:
        os.sched_setaffinity(0, sorted(os.sched_getaffinity(0))[:cpus])
    rollout = 16 if quick else 128
    cfg = compose_train_config(BASE + overrides + [f"trainer.rollout_length={rollout}", f"trainer.total_frames={10**9}"])
    updates = QUICK_UPDATES if quick else updates
    out = {"label": label, "env_only_fps": _env_only(cfg, 16 if quick else 128), "cores": len(os.sched_getaffinity(0)),
           "frames_per_update": NUM_ENVS * rollout}
    if index == 0:
        out["resets"] = _resets(cfg)
        out["resets_off"] = _resets(cfg, cache_mib=0.0)  # env.episode_cache_mib's on/off row, same process
    for trained in (False, True):
        out["trained" if trained else "fresh"] = _train(cfg, updates, trained)
    return out




def run(quick: bool) -> str:
    load_before = os.getloadavg()[0]
    results = run_cases_in_processes("benchmarks.bench_training", len(CASES), quick)
    load_after = os.getloadavg()[0]
    rows = []
    for (label, overrides, cpus, target, _), r in zip(CASES, results):
        for policy in ("fresh", "trained"):
            t = r[policy]
            share = t["fps"] / r["env_only_fps"]
            verdict = "" if target is None else (" (meets)" if t["fps"] >= target else " (misses)")
            ceiling = compute_ceiling(r, t)
            rows.append([label, "fresh" if policy == "fresh" else "trained-like", f"{t['episode_length']:.0f}",
                         f"{t['fps']:,.0f}", f"{r['env_only_fps']:,.0f}", f"{100 * share:.0f}%",
                         f"≥ {target:,.0f}{verdict}" if target else "",
                         "-" if ceiling is None else f"{ceiling:,.0f}",
                         f"{t['env_s'] + t['policy_s']:.2f}", f"{t['update_s']:.2f}"])
    head = ["case", "policy", "episode length, steps", "train frames/s", "env-only frames/s (same run)",
            "train / env-only", "target", "ceiling frames/s (same run)", "collect s / update", "update s / update"]
    resets = results[0]["resets"]
    settings = "; ".join(f"{label}: `{' '.join(ov)}`" + (f" (pinned to {cpus} CPU)" if cpus else "")
                         for label, ov, cpus, _, _ in CASES)
    lines = [
        "## Training throughput (end-to-end PPO, resets included)",
        "",
        f"`falcon-train {' '.join(BASE)}` plus each case's overrides ({settings}); "
        f"rollout {16 if quick else 128} steps, social-proc-home/train ({resets['episodes']} episodes). Each case in its "
        f"own process; medians over {QUICK_UPDATES if quick else '/'.join(str(c[4]) for c in CASES)} timed updates "
        "(per case, in order) after a warm-up update, from the fresh "
        f"policy and from a trained-like one (STOP logit {TRAINED_STOP_BIAS:+.0f}). Env-only: the same env with random "
        "actions in the same process before training. Machine load (1-minute load average): "
        f"{load_before:.1f} at the start, {load_after:.1f} at the end, on {os.cpu_count()} cores.",
        "",
        table(head, rows),
        "",
        "Ceiling: the most frames/s these kernels allow on the case's cores, "
        "`cores × frames per update / (collect + GAE + update seconds per update)`, each part timed in this run on "
        "one core of its own (a one-thread learner beside the one-thread collection process of "
        "`trainer.policy_lag=1` on 2 cores, or both on the one core of a pinned process); a case whose ceiling is "
        "below its target cannot meet it by packing the work better, only by doing less or faster work. '-': a "
        "2-thread learner's or renderer's seconds are not one core's. Collect = env + the behaviour policy's forward.",
        "",
        "Episode resets (tiny 64² case's env, one sub-env at a time, B = 16): simulator construction, which prepares "
        f"every episode, {resets['build_s']:.1f} s for {resets['episodes']} episodes; a reset "
        f"{resets['reset_first_ms']:.2f} ms (median; p99 {resets['reset_first_p99_ms']:.2f}) on an episode's first "
        f"draw and {resets['reset_again_ms']:.2f} ms (p99 {resets['reset_again_p99_ms']:.2f}) on later draws, its first "
        "frame rendered included. Target: ≤ 2 ms, first draw or not.",
        "",
        table(["episode preparation", "config key (off)", "simulator construction, s", "reset, first draw, ms (p99)",
               "reset, later draws, ms (p99)"],
              [[label, "`env.episode_cache_mib=0`", f"{r['build_s']:.1f}",
                f"{r['reset_first_ms']:.2f} ({r['reset_first_p99_ms']:.2f})",
                f"{r['reset_again_ms']:.2f} ({r['reset_again_p99_ms']:.2f})"]
               for label, r in (("on: every goal field computed at construction", resets),
                                ("off: fields computed when drawn (an LRU of B + 1)", results[0]["resets_off"]))]),
        "",
        heads_cost.section(quick),
        "",
        f"Target: the heads' share of a tiny update ≤ {HEADS_SHARE_TARGET:.0%}.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    return case_main("one case of the training benchmark (prints one JSON line)", run_case, argv)


if __name__ == "__main__":
    sys.exit(main())

"""DAgger training throughput (``experiment=pointnav_imitation``): the collection/update overlap on against off.

The run that makes the shipped tiny start (``conf/experiment/pointnav_imitation.yaml``)
as users run it: social-proc-home/train as shipped (8 scenes, 400 episodes,
human-free), B = 16, rollout 64, 4 epochs, Hydra-composed from the same
overrides a user types. Each case runs in its own process
(``python -m benchmarks.bench_dagger --case N``): ``trainer.policy_lag=1`` (the
collection, env + learner copy + A* expert, in one worker process while the
learner updates) and ``trainer.policy_lag=0`` (collect, then update, in this
process), both with the thread settings the config gives them. Each case is
timed in the run's two regimes, β held fixed: the expert acting (β = 1, the
run's start, from a fresh policy) and the learner acting (β = 0, the rest of
the run, from the shipped ``tiny-64`` start, whose episodes last as long as a
navigating policy's). Throughput is the trainer's own ``fps/total`` per update,
the median over timed updates after a warm-up update.
"""

from __future__ import annotations

import os
import sys
import tempfile

from benchmarks.common import case_main, compose_train_config, run_cases_in_processes, table, timed_updates

BASE = ["experiment=pointnav_imitation", "trainer.validation.episodes=0", "logger.progress_bar=false",
        "trainer.checkpoint_every=100000", f"trainer.total_frames={10**9}"]
#: (label, overrides)
CASES = (
    ("overlap (policy_lag=1)", ["trainer.policy_lag=1"]),
    ("no overlap (policy_lag=0)", ["trainer.policy_lag=0"]),
)
#: (label, overrides): β held fixed, and where the policy starts
REGIMES = (
    ("expert acting (β = 1), fresh policy", ["imitation.beta_start=1.0", "imitation.beta_end=1.0", "init_from=null"]),
    ("learner acting (β = 0), from tiny-64", ["imitation.beta_start=0.0", "imitation.beta_end=0.0",
                                               "init_from=pretrained:tiny-64"]),
)
UPDATES, QUICK_UPDATES = 20, 2




def _train(cfg, updates: int) -> dict:
    from falcon.trainer.imitation import DAggerTrainer

    with tempfile.TemporaryDirectory() as run_dir:
        med = timed_updates(DAggerTrainer(cfg, run_dir), updates)
    return {"fps": med["fps/total"], "env_s": med["time/env_s"], "expert_s": med["time/expert_s"],
            "learner_s": med["time/policy_forward_s"], "update_s": med["time/update_s"],
            "wait_s": med["time/collect_wait_s"], "episode_length": med.get("episode/num_steps", float("nan"))}


def run_case(index: int, quick: bool) -> dict:
    """One case in this process: both regimes."""
    label, overrides = CASES[index]
    out = {"label": label}
    for regime, regime_overrides in REGIMES:
        cfg = compose_train_config(BASE + overrides + regime_overrides)
        out[regime] = _train(cfg, QUICK_UPDATES if quick else UPDATES)
    return out




def run(quick: bool) -> str:
    load_before = os.getloadavg()[0]
    results = run_cases_in_processes("benchmarks.bench_dagger", len(CASES), quick)
    load_after = os.getloadavg()[0]
    rows = []
    for regime, _ in REGIMES:
        base = results[-1][regime]["fps"]  # the no-overlap case, same run
        for (label, _), r in zip(CASES, results):
            t = r[regime]
            rows.append([regime, label, f"{t['episode_length']:.0f}", f"{t['fps']:,.0f}", f"{t['fps'] / base:.2f}×",
                         f"{t['env_s']:.2f}", f"{t['learner_s']:.2f}", f"{t['expert_s']:.2f}", f"{t['update_s']:.2f}",
                         f"{t['wait_s']:.2f}"])
    head = ["regime", "case", "episode length, steps", "train frames/s", "against no overlap (same run)",
            "env s / update", "learner s / update", "A* expert s / update", "update s / update",
            "waited for the batch, s"]
    settings = "; ".join(f"{label}: `{' '.join(ov)}`" for label, ov in CASES)
    regimes = "; ".join(f"{label}: `{' '.join(ov)}`" for label, ov in REGIMES)
    updates = QUICK_UPDATES if quick else UPDATES
    return "\n".join([
        "## DAgger training throughput (experiment=pointnav_imitation): overlap on against off",
        "",
        f"`falcon-train {' '.join(BASE)}` plus each case's overrides ({settings}) and each regime's ({regimes}); "
        "B = 16, rollout 64 (1,024 frames an update), 4 epochs, social-proc-home/train human-free. Each case in its "
        f"own process; medians over {updates} timed updates after a warm-up update. With the overlap the env, learner "
        "and expert seconds are the collection's, in the worker, hidden behind the update but for the wait. Machine "
        f"load (1-minute load average): {load_before:.1f} at the start, {load_after:.1f} at the end, on "
        f"{os.cpu_count()} cores.",
        "",
        table(head, rows),
    ])


def main(argv: list[str] | None = None) -> int:
    return case_main("one case of the DAgger benchmark (prints one JSON line)", run_case, argv)


if __name__ == "__main__":
    sys.exit(main())

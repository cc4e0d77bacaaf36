"""Shared helpers for the benchmark scripts: timing medians and machine facts."""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path


def machine_info() -> str:
    """One line naming the machine the numbers were measured on."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    mem_gib = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    return f"{cpu}, {os.cpu_count()} cores, {mem_gib:.0f} GiB, Python {platform.python_version()}"


def median_seconds(fn: Callable[[], object], repeats: int = 5, warmup: int = 1) -> float:
    """Median wall time of ``fn()`` over ``repeats`` calls after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def table(header: list[str], rows: list[list[object]]) -> str:
    """A markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def compose_train_config(overrides: list[str]):
    """The ``TrainConfig`` ``falcon-train`` builds from these Hydra overrides."""
    from hydra import compose, initialize_config_module

    from falcon.trainer.config import register_configs, to_train_config

    register_configs()
    with initialize_config_module(config_module="falcon.conf", version_base="1.3"):
        return to_train_config(compose("config", overrides=overrides))


def run_cases_in_processes(module: str, count: int, quick: bool) -> list[dict]:
    """``python -m MODULE --case N [--quick]`` for N < ``count``, one process each; the JSON line each prints last."""
    results = []
    for i in range(count):
        done = subprocess.run([sys.executable, "-m", module, "--case", str(i)] + (["--quick"] if quick else []),
                              check=True, capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1])
        results.append(json.loads(done.stdout.strip().splitlines()[-1]))
    return results


def timed_updates(trainer, updates: int) -> dict[str, float]:
    """Medians of a trainer's numeric scalars over ``updates`` updates after a warm-up one; stops its collection."""
    rows = []
    try:
        for i in range(updates + 1):  # update 0: warm-up (first collector or worker, allocator, lazy inits)
            scalars = trainer.train_step()
            if i:
                rows.append(scalars)
    finally:
        trainer._close_collector()
        trainer.logger.close()
    return {k: statistics.median(r[k] for r in rows) for k in rows[0] if isinstance(rows[0][k], (int, float))}


def case_main(description: str, run_case: Callable[[int, bool], dict], argv: list[str] | None = None) -> int:
    """``--case N [--quick]``: runs one case and prints its result as one JSON line (:func:`run_cases_in_processes`)."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--case", type=int, required=True)
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    print(json.dumps(run_case(args.case, args.quick)))
    return 0

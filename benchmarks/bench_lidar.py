"""SocialNav env throughput with the planar lidar (issue 21) against the depth camera, measured in the same run.

The bench_env setup (``benchmarks.bench_env.bench_config``: B = 16 sub-environments,
6 dataset humans each, 2 renderer threads, embree, ``make_env`` with the reward
stack, stepped through ``step_and_maybe_reset``), once per sensor choice:
``env.sensors=[depth]`` at 64² and 128², ``[lidar]`` (360 beams), and
``[depth, lidar]`` at 128². Random moves (STOP left out, as in bench_env's second
policy). Envs are timed in alternating chunks so that load from other processes
hits each alike; medians of the chunks are quoted, with each row's speed against
depth at 128².

    python -m benchmarks.bench_lidar            # quick
    python -m benchmarks.bench_lidar --full
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import time

import torch

from benchmarks.bench_env import BATCH, POLICIES, THREADS, _alternate, bench_config
from benchmarks.common import table
from falcon import keys
from falcon.envs.make_env import make_env, make_world

#: (label, env.sensors, depth resolution); the baseline of the ratios is the row named BASELINE
CASES = (("depth 64²", ["depth"], 64), ("depth 128²", ["depth"], 128), ("lidar, 360 beams", ["lidar"], 128),
         ("depth 128² + lidar", ["depth", "lidar"], 128))
BASELINE = "depth 128²"
LOW_ACTION = POLICIES["random moves"]


class SensorRunner:
    """The bench_env env with ``env.sensors`` set, stepped by seeded random moves."""

    def __init__(self, world, sensors: list[str], resolution: int, seed: int = 0):
        cfg = dataclasses.replace(bench_config(resolution), sensors=list(sensors))
        self.env = make_env(cfg, world=world, seed=seed)
        self.gen = torch.Generator().manual_seed(seed)
        for _ in range(math.ceil(len(world.episodes) / BATCH) + 1):  # warm the crowd's path cache, as bench_env
            self.td = self.env.reset()

    def run(self, steps: int) -> float:
        """Seconds for ``steps`` env steps (with the resets they cause)."""
        td = self.td
        t0 = time.perf_counter()
        for _ in range(steps):
            td[keys.ACTION] = torch.randint(LOW_ACTION, 4, (BATCH,), generator=self.gen)
            _, td = self.env.step_and_maybe_reset(td)
        elapsed = time.perf_counter() - t0
        self.td = td
        return elapsed

    def close(self) -> None:
        self.env.close()


def run(quick: bool) -> str:
    torch.set_num_threads(1)  # torch's threads would fight the renderer's on 2 cores
    world = make_world(bench_config(CASES[0][2]))
    rounds, chunk = (3, 12) if quick else (9, 40)
    runners = [SensorRunner(world, sensors, n) for _, sensors, n in CASES]
    for r in runners:
        r.run(5)  # warm-up
    times = _alternate([functools.partial(r.run, chunk) for r in runners], rounds)
    for r in runners:
        r.close()
    base = times[[label for label, _, _ in CASES].index(BASELINE)]
    rows = [[label, f"{chunk * BATCH / t:,.0f}", f"{base / t:.2f}x"] for (label, _, _), t in zip(CASES, times)]
    return "\n".join([
        "## SocialNav env with the planar lidar against the depth camera (B = 16, 6 humans, reward stack)",
        "",
        f"`make_env` on bench_env's split ({len(world.scenes)} scenes, {len(world.episodes)} episodes), B = {BATCH}, "
        f"{THREADS} renderer threads (embree), `torch.set_num_threads(1)`, random moves (no STOP), stepped with "
        f"`step_and_maybe_reset`; medians of {rounds} alternating chunks of {chunk} steps. The lidar: "
        "`env.lidar_beams=360`, 10 m, cast with the depth renderer's embree scenes and threads (shared with the "
        "camera in the last row).",
        "",
        table(["env.sensors", "env steps/s", f"vs {BASELINE}"], rows),
    ])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="full run instead of --quick")
    args = parser.parse_args(argv)
    print(run(quick=not args.full))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

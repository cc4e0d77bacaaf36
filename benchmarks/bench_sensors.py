"""SocialNav env throughput with the planar lidar and with velocity actions ([sensors]) against the depth camera
and the discrete actions, measured in the same run.

The bench_env setup (``benchmarks.bench_env.bench_config``: B = 16 sub-environments,
6 dataset humans each, 2 renderer threads, embree, ``make_env`` with the reward
stack, stepped through ``step_and_maybe_reset``), once per case: discrete actions
with ``env.sensors=[depth]`` at 64² and 128², ``[lidar]`` (360 beams) and
``[depth, lidar]`` at 128²; ``env.action=velocity`` with depth at 128² and with
the lidar alone. Random moves (discrete: STOP left out, as in bench_env's second
policy; velocity: commands uniform in the box, which end an episode only inside
the success radius). Envs are timed in alternating chunks so that load from
other processes hits each alike; medians of the chunks are quoted, with each
row's speed against discrete depth at 128².

    python -m benchmarks.bench_sensors            # quick
    python -m benchmarks.bench_sensors --full
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import os
import time

import torch

from benchmarks.bench_env import BATCH, POLICIES, THREADS, _alternate, bench_config
from benchmarks.common import table
from falcon import keys
from falcon.envs.make_env import make_env, make_world

#: (label, env.sensors, depth resolution, env.action); the baseline of the ratios is the row named BASELINE
CASES = (("depth 64²", ["depth"], 64, "discrete"), ("depth 128²", ["depth"], 128, "discrete"),
         ("lidar, 360 beams", ["lidar"], 128, "discrete"), ("depth 128² + lidar", ["depth", "lidar"], 128, "discrete"),
         ("velocity, depth 128²", ["depth"], 128, "velocity"), ("velocity, lidar", ["lidar"], 128, "velocity"))
BASELINE = "depth 128²"
LOW_ACTION = POLICIES["random moves"]


class SensorRunner:
    """The bench_env env with ``env.sensors`` and ``env.action`` set, stepped by seeded random moves."""

    def __init__(self, world, sensors: list[str], resolution: int, action: str = "discrete", seed: int = 0):
        cfg = dataclasses.replace(bench_config(resolution), sensors=list(sensors), action=action)
        self.env = make_env(cfg, world=world, seed=seed)
        self.gen = torch.Generator().manual_seed(seed)
        self.velocity = action == "velocity"
        if self.velocity:  # the env's box (its spec's bounds carry the batch dim)
            space = self.env.action_spec.space
            self.low, self.high = space.low.reshape(-1, 2)[0], space.high.reshape(-1, 2)[0]
        for _ in range(math.ceil(len(world.episodes) / BATCH) + 1):  # warm the crowd's path cache, as bench_env
            self.td = self.env.reset()

    def run(self, steps: int) -> float:
        """Seconds for ``steps`` env steps (with the resets they cause)."""
        td = self.td
        t0 = time.perf_counter()
        for _ in range(steps):
            td[keys.ACTION] = self._action()
            _, td = self.env.step_and_maybe_reset(td)
        elapsed = time.perf_counter() - t0
        self.td = td
        return elapsed

    def _action(self) -> torch.Tensor:
        if self.velocity:
            return self.low + (self.high - self.low) * torch.rand(BATCH, 2, generator=self.gen)
        return torch.randint(LOW_ACTION, 4, (BATCH,), generator=self.gen)

    def close(self) -> None:
        self.env.close()


def run(quick: bool) -> str:
    torch.set_num_threads(1)  # torch's threads would fight the renderer's on 2 cores
    load_start = os.getloadavg()[0]
    world = make_world(bench_config(CASES[0][2]))
    rounds, chunk = (3, 12) if quick else (9, 40)
    runners = [SensorRunner(world, sensors, n, action) for _, sensors, n, action in CASES]
    for r in runners:
        r.run(5)  # warm-up
    times = _alternate([functools.partial(r.run, chunk) for r in runners], rounds)
    for r in runners:
        r.close()
    base = times[[case[0] for case in CASES].index(BASELINE)]
    rows = [[label, action, f"{chunk * BATCH / t:,.0f}", f"{base / t:.2f}x"]
            for (label, _, _, action), t in zip(CASES, times)]
    return "\n".join([
        "## SocialNav env with the planar lidar and velocity actions (B = 16, 6 humans, reward stack)",
        "",
        f"`make_env` on bench_env's split ({len(world.scenes)} scenes, {len(world.episodes)} episodes), B = {BATCH}, "
        f"{THREADS} renderer threads (embree), `torch.set_num_threads(1)`, random moves (discrete: no STOP; velocity: "
        "uniform in the box), stepped with "
        f"`step_and_maybe_reset`; medians of {rounds} alternating chunks of {chunk} steps. The lidar: "
        "`env.lidar_beams=360`, 10 m, cast with the depth renderer's embree scenes and threads (shared with the "
        "camera in the depth + lidar row). 1-minute load average (`uptime`, which lags other jobs' pauses) "
        f"{load_start:.1f} at the start, {os.getloadavg()[0]:.1f} at the end, on 2 cores.",
        "",
        table(["env.sensors", "env.action", "env steps/s", f"vs {BASELINE} (discrete)"], rows),
    ])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full", action="store_true", help="full run instead of --quick")
    args = parser.parse_args(argv)
    print(run(quick=not args.full))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""SocialNav env throughput (issue 4): env steps/s against the raw ray-casting ceiling, measured in the same run.

B = 16 sub-environments with 6 dataset humans each (a ``social-proc-home``
train-like split: a home and an office scene, 4 episodes each, the population
bins set to 6 humans; cached in its own folder under the data root so that it
never replaces a user's default train split), at 64², 128², 256²:

- env: ``TransformedEnv(SocialNavEnv)`` with ``InitTracker`` and the SPEC §4
  reward stack (``make_env``), stepped through ``step_and_maybe_reset`` as a
  collector does, actions from a seeded generator. Two policies: uniform random
  over the 4 actions (STOP a quarter of the time, so episodes last ~4 steps and
  every step has partial resets, each of which renders the new episodes' first
  frames: about 1.25 images per env step), and random moves (STOP excluded:
  episodes end at human collisions or max_steps, the shape of a trained policy).
- ceiling: the same cameras' rays (``benchmarks.bench_depth._camera_rays``,
  the poses recorded during the env run) cast straight into embree, split over
  the same 2 threads, with nothing else. No embree-based env step can beat it.
- gl: the env with ``renderer_backend="gl"`` when moderngl + EGL are available.

Env and ceiling are timed in alternating chunks so that load from other
processes hits both alike; medians of the chunks are quoted. One extra run at
128² is profiled by timing the simulator's parts. Peak RSS is measured in a
fresh process per resolution (``resource.getrusage``). Targets (issue 4): env
>= 80% of the ceiling, >= 1,000 steps/s at 128², peak RSS <= 2 GiB at B = 16.
"""

from __future__ import annotations

import argparse
import collections
import functools
import math
import os
import resource
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch
from embreex import mesh_construction, rtcore_scene

from benchmarks.bench_depth import _camera_rays
from benchmarks.common import table
from falcon import keys
from falcon.envs.config import EnvConfig
from falcon.sim.episodes.datasets import data_root
from falcon.sim.camera.depth_gl import gl_available
from falcon.envs.make_env import make_env, make_world

BATCH = 16
HUMANS = 6
THREADS = 2
RESOLUTIONS = (64, 128, 256)
PROFILE_RESOLUTION = 128
# A train-like split of social-proc-home with every episode at the full 6 humans.
DATASET = {"num_scenes": 2, "episodes_per_scene": 4,
           "sampler": {"population": {"edges_m2": [], "counts": [[HUMANS, HUMANS]]}}}
POLICIES = {"random": 0, "random moves": 1}  # name -> lowest action drawn (1 leaves STOP out)


def bench_config(resolution: int, backend: str = "embree") -> EnvConfig:
    data_dir = str(data_root() / "bench-env")  # not the default cache: other options would rebuild its train split
    return EnvConfig(dataset="social-proc-home", split="train", data_dir=data_dir, extra=dict(DATASET), num_envs=BATCH,
                     resolution=resolution, renderer_threads=THREADS, renderer_backend=backend,
                     episode_order="sequential")


class EnvRunner:
    """An env stepped by a seeded random policy; records the camera poses it renders."""

    def __init__(self, world, resolution: int, backend: str = "embree", seed: int = 0):
        self.env = make_env(bench_config(resolution, backend), world=world, seed=seed)
        self.sim = self.env.base_env.sim
        self.gen = torch.Generator().manual_seed(seed)
        # Sequential episodes: a few full resets visit every episode once, so the crowd's
        # path cache is warm before timing (planning is a one-off cost per episode).
        for _ in range(math.ceil(len(world.episodes) / BATCH) + 1):
            self.td = self.env.reset()
        self.views: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def run(self, steps: int, low_action: int = 0, record: bool = False) -> float:
        """Seconds for ``steps`` env steps (with the resets they cause)."""
        td = self.td
        t0 = time.perf_counter()
        for _ in range(steps):
            td[keys.ACTION] = torch.randint(low_action, 4, (BATCH,), generator=self.gen)
            _, td = self.env.step_and_maybe_reset(td)
            if record:
                sim = self.sim
                self.views.append((sim.scene_index.copy(), sim.pose.copy(), sim._floor_z[sim.scene_index]))
        elapsed = time.perf_counter() - t0
        self.td = td
        return elapsed

    def close(self) -> None:
        self.env.close()
        self.sim.renderer.close()


class Ceiling:
    """The env's camera rays cast straight into embree (one scene per mesh), over ``THREADS`` threads."""

    def __init__(self, world, resolution: int, views, renderer, pool: ThreadPoolExecutor):
        self.pool, self.n, self.max_depth = pool, resolution, renderer.max_depth
        self.scenes = []
        for scene in world.scenes:
            s = rtcore_scene.EmbreeScene(robust=False)
            mesh_construction.TriangleMesh(s, np.ascontiguousarray(scene.mesh.triangles, dtype=np.float32))
            self.scenes.append(s)
        self.batches = [self._batch(*view, renderer.camera_height) for view in views]
        self.k = 0
        # A fair race: the ceiling's rays give the renderer's image (humans aside).
        scene_index, poses, floor_z = views[0]
        direct = np.concatenate([scene.run(o, d, self.max_depth, "DISTANCE") for part in self.batches[0]
                                 for scene, o, d in part])
        plain = renderer.render(scene_index, poses, floor_z, None, None).reshape(-1)
        assert np.allclose(plain, np.minimum(direct, self.max_depth) / self.max_depth, atol=1e-5), "rays disagree"

    def _batch(self, scene_index, poses, floor_z, camera_height):
        """Per thread: [(scene, origins, directions)] over contiguous rays, cut where the scene changes."""
        per_env = [_camera_rays(poses[i : i + 1], float(floor_z[i]), self.n, camera_height) for i in range(BATCH)]
        origins = np.concatenate([o for o, _ in per_env])
        dirs = np.concatenate([d for _, d in per_env])
        rays = self.n * self.n
        cuts = np.linspace(0, len(origins), THREADS + 1).round().astype(int)
        parts = []
        for a, b in zip(cuts[:-1], cuts[1:]):
            calls, start = [], a
            while start < b:
                env = start // rays
                end = b
                same = np.flatnonzero(scene_index[env:] != scene_index[env])
                if len(same):
                    end = min(b, (env + int(same[0])) * rays)
                calls.append((self.scenes[int(scene_index[env])], origins[start:end], dirs[start:end]))
                start = end
            parts.append(calls)
        return parts

    def _cast(self, calls) -> None:
        for scene, o, d in calls:
            scene.run(o, d, self.max_depth, "DISTANCE")

    def run(self, batches: int) -> float:
        """Seconds for ``batches`` batches of B images."""
        t0 = time.perf_counter()
        for _ in range(batches):
            parts = self.batches[self.k % len(self.batches)]
            self.k += 1
            futures = [self.pool.submit(self._cast, calls) for calls in parts[1:]]
            self._cast(parts[0])
            for f in futures:
                f.result()
        return time.perf_counter() - t0


def _alternate(fns, rounds: int) -> list[float]:
    """Median seconds of each function over ``rounds`` alternating calls."""
    times = [[] for _ in fns]
    for _ in range(rounds):
        for k, fn in enumerate(fns):
            times[k].append(fn())
    return [statistics.median(t) for t in times]


# --- where the time goes ---------------------------------------------------------------
class PartTimers:
    """Wall time of the simulator's parts, by wrapping the instances' methods (no profiler overhead)."""

    def __init__(self, runner: EnvRunner):
        env, sim = runner.env, runner.sim
        self.acc: collections.Counter = collections.Counter()
        self._phase = "step"
        self._wrap(sim, "step", "sim.step", phase="step")
        self._wrap(sim, "reset", "sim.reset", phase="reset")
        self._wrap(sim.renderer, "render", "render ({phase})")
        self._wrap(sim.crowd, "step", "crowd step + futures")
        self._wrap(sim.crowd, "futures", "crowd step + futures")
        self._wrap(sim.crowd, "reset", "crowd reset (plans from cache)")
        self._wrap(sim.motion, "step", "robot")
        self._wrap(sim.metrics, "update", "metrics")
        self._wrap(sim, "_geodesic_now", "geodesic lookup")
        base = env.base_env
        self._wrap(base, "_observation", "tensordict building")
        self._wrap(base, "_step", "env._step")
        self._wrap(base, "_reset", "env._reset")

    def _wrap(self, obj, name: str, label: str, phase: str | None = None) -> None:
        fn = getattr(obj, name)

        def timed(*args, **kwargs):
            previous = self._phase
            if phase is not None:
                self._phase = phase
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.acc[label.format(phase=self._phase)] += time.perf_counter() - t0
                self._phase = previous

        setattr(obj, name, timed)

    def rows(self, total: float, steps: int) -> list[list[str]]:
        a = self.acc
        parts = {k: a[k] for k in ("render (step)", "render (reset)", "crowd step + futures",
                                   "crowd reset (plans from cache)", "robot", "geodesic lookup", "metrics")}
        parts["other simulator (collisions, flags, episode picks)"] = (
            a["sim.step"] + a["sim.reset"] - sum(parts.values()))
        parts["tensordict building"] = a["tensordict building"]
        parts["env reward/done tensors"] = a["env._step"] + a["env._reset"] - a["sim.step"] - a["sim.reset"] - a[
            "tensordict building"]
        parts["TorchRL step/reset + transforms"] = total - a["env._step"] - a["env._reset"]
        return [[name, f"{1e3 * t / steps:.2f}", f"{t / total:.0%}"] for name, t in parts.items()]


def profile(world, resolution: int, steps: int) -> tuple[str, float]:
    runner = EnvRunner(world, resolution)
    runner.run(10)
    timers = PartTimers(runner)
    total = runner.run(steps)
    runner.close()
    rate = steps * BATCH / total
    text = table(["part", "ms per env step (B = 16)", "share"], timers.rows(total, steps))
    return text, rate


# --- peak memory ----------------------------------------------------------------------------
# glibc serves allocations from this size up with mmap (returned to the system at free)
# when set; without it, the threshold adapts upwards and freed blocks stay in the heap.
MMAP_THRESHOLD_ENV = {"MALLOC_MMAP_THRESHOLD_": str(2**20)}


def peak_rss_gib(resolution: int, steps: int = 60, env: dict | None = None) -> float:
    """Peak resident memory (GiB) of a fresh process that builds the B = 16 env and steps it.

    The child reads its own high-water mark (``VmHWM``): ``getrusage``'s ``ru_maxrss``
    would include this (parent) process's peak, inherited through fork/vfork + exec.
    ``env``: extra environment variables of the child.
    """
    out = subprocess.run([sys.executable, "-m", "benchmarks.bench_env", "--rss", str(resolution), "--steps", str(steps)],
                         capture_output=True, text=True, check=True, env={**os.environ, **(env or {})})
    return float(out.stdout.strip().splitlines()[-1])


def _rss_child(resolution: int, steps: int) -> None:
    torch.set_num_threads(1)
    runner = EnvRunner(make_world(bench_config(resolution)), resolution)
    runner.run(steps)
    runner.close()
    print(_vm_hwm_kib() / 2**20)


def _vm_hwm_kib() -> float:
    """This process's peak resident set (KiB): /proc/self/status VmHWM, else getrusage."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1])
    except OSError:
        pass
    return float(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)  # KiB on Linux


# --- the benchmark ----------------------------------------------------------------------------
def run(quick: bool) -> str:
    torch.set_num_threads(1)  # torch's threads would fight the renderer's on 2 cores
    world = make_world(bench_config(RESOLUTIONS[0]))
    assert all(e.human_num == HUMANS for e in world.episodes), "the benchmark split must have 6 humans per episode"
    rounds, chunk = (3, 12) if quick else (9, 40)
    with_gl = gl_available()
    pool = ThreadPoolExecutor(THREADS - 1)
    rows = []
    for n in RESOLUTIONS:
        runner = EnvRunner(world, n)
        runner.run(chunk, record=True)  # warm-up; its poses are the ceiling's views
        ceiling = Ceiling(world, n, runner.views, runner.sim.renderer, pool)
        fns = [functools.partial(ceiling.run, chunk)]
        fns += [functools.partial(runner.run, chunk, low) for low in POLICIES.values()]
        gl_runner = None
        if with_gl:
            gl_runner = EnvRunner(world, n, backend="gl")
            gl_runner.run(5)
            fns.append(functools.partial(gl_runner.run, chunk, 0))
        times = _alternate(fns, rounds)
        t_ceiling = times[0]
        row = [f"{n}²", f"{chunk * BATCH / t_ceiling:,.0f}"]
        for t in times[1 : 1 + len(POLICIES)]:
            row += [f"{chunk * BATCH / t:,.0f}", f"{t_ceiling / t:.0%}"]
        if gl_runner is not None:
            row += [f"{chunk * BATCH / times[-1]:,.0f}", f"{t_ceiling / times[-1]:.0%}"]
            gl_runner.close()
        rows.append(row)
        runner.close()
    pool.shutdown()

    breakdown, profiled_rate = profile(world, PROFILE_RESOLUTION, 60 if quick else 200)
    rss = {n: peak_rss_gib(n) for n in ((256,) if quick else RESOLUTIONS)}
    rss_mmap = peak_rss_gib(max(RESOLUTIONS), env=MMAP_THRESHOLD_ENV)

    header = ["resolution", "ceiling: raw embree, img/s"]
    for name in POLICIES:
        header += [f"env, {name} policy, steps/s", "/ ceiling"]
    if with_gl:
        header += ["env, gl backend, random policy, steps/s", "/ embree ceiling"]
    gl_note = "" if with_gl else " The GL backend (moderngl + EGL) is not available here, so it is not measured."
    rss_text = ", ".join(f"{n}²: {v:.2f} GiB" for n, v in rss.items())
    return "\n".join([
        "## SocialNav env (B = 16, 6 humans, reward stack) against the ray-casting ceiling",
        "",
        f"`make_env` on a social-proc-home train-like split ({len(world.scenes)} scenes, {len(world.episodes)} episodes, "
        f"{HUMANS} humans each), B = {BATCH}, {THREADS} renderer threads, `torch.set_num_threads(1)`, stepped with "
        f"`step_and_maybe_reset`; medians of {rounds} alternating chunks of {chunk} steps. Ceiling = the same cameras' "
        "rays cast straight into embree over the same threads (no ray building, humans, crowd, robot, tensordicts). "
        "The random policy calls STOP a quarter of the time, so about 4 of the 16 sub-environments reset per step and "
        "their first frames are rendered too (~1.25 images per env step); random moves leave STOP out. "
        "Targets: >= 80% of the ceiling, >= 1,000 steps/s at 128², peak RSS <= 2 GiB." + gl_note,
        "",
        table(header, rows),
        "",
        f"Where the time goes at {PROFILE_RESOLUTION}² (random policy, one run, {profiled_rate:,.0f} steps/s while "
        "timed part by part):",
        "",
        breakdown,
        "",
        f"Peak RSS (VmHWM) of a fresh process building and stepping the B = {BATCH} env: {rss_text}; "
        f"{max(RESOLUTIONS)}² with `MALLOC_MMAP_THRESHOLD_=1048576`: {rss_mmap:.2f} GiB. The difference is glibc "
        "heap fragmentation, not live data: TorchRL builds the transformed env's specs at the first reset by cloning "
        "the output spec once per transform and per parent lookup (~250 clones with this stack); the depth spec is "
        "`Unbounded` so that those clones do not materialise full-batch low/high tensors (a `Bounded` one peaked at "
        "2.8 GiB at 256²). The working set after that reset is ~0.8 GiB.",
    ])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rss", type=int, default=None, help="child mode: print the peak RSS (GiB) at this resolution")
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--full", action="store_true", help="full run instead of --quick")
    args = parser.parse_args(argv)
    if args.rss is not None:
        _rss_child(args.rss, args.steps)
    else:
        print(run(quick=not args.full))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

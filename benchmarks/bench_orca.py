"""ORCA + human behaviour step throughput (agent-steps/s) in furnished procedural scenes.

B sub-environments x 6 walking humans, each env on one of a few procedural
scenes (home / office / hall); one :meth:`Crowd.step` plans every human's
preferred velocity, runs ORCA against the other humans and the scene's
obstacle polygons, moves them and advances their schedules. The numba kernel
runs single-threaded (the default) and on numba's thread pool; the baseline is
the same ORCA driven from Python one sub-environment at a time
(:func:`orca_step` per env), and the RVO2 C++ library through ``pyrvo`` when
that is installed. Target: >= 1,000,000 agent-steps/s at B = 64.

The neighbour-search rows time one :func:`orca_step` of N agents in an open
100 x 100 m area (no obstacles, random preferred velocities) with
``OrcaParams.neighbor_search`` "grid" against "scan" (the same neighbours,
tests/test_orca_neighbors.py), the two alternating in one run; the crossover
rows do the same for B = 64 batch elements of fewer agents at that density,
which is where "auto" switches to the grid. Target: 1,000 agents <= 1.2 ms per
step with the default search.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from benchmarks.common import median_seconds, table
from falcon.sim.crowd.crowd import Crowd, CrowdConfig
from falcon.sim.navigation.navgrid import build_navgrid
from falcon.sim.crowd.obstacles import ObstacleSet, obstacles_for_navgrid
from falcon.sim.crowd.orca import OrcaParams, orca_step
from falcon.sim.crowd.orca_neighbors import grid_min_agents
from falcon.sim.scenes.procedural import generate_scene

HUMANS = 6
TARGET = 1_000_000
OPEN_SIDE = 100.0  # m, the open area of the neighbour-search rows
OPEN_SIZES = (50, 200, 1000)  # agents, one batch element
CROSSOVER_SIZES = (8, 16, 32, 64, 128, 256)  # agents per batch element, at OPEN_SIZES[-1]'s density
CROSSOVER_BATCH = 64
NEIGHBOR_TARGET_MS = 1.2  # per step of 1,000 agents, default search


def _scenes(quick: bool):
    picks = [("home", 1), ("office", 0)] if quick else [("home", 1), ("home", 2), ("office", 0), ("hall", 0)]
    out = []
    for family, seed in picks:
        grid = build_navgrid(generate_scene(family, seed))
        out.append((f"{family}_{seed}", grid, ObstacleSet.from_polygons(obstacles_for_navgrid(grid))))
    return out


def _episodes(scenes, per_scene: int, rng):
    """(scene index, waypoints (6, 3, 2), speeds (6,)) pool, humans on each scene's largest island."""
    pool = []
    for s, (_, grid, _) in enumerate(scenes):
        for _ in range(per_scene):
            pts = grid.sample_navigable(rng, HUMANS * 3, clearance=0.4, island=grid.largest_island())
            pool.append((s, pts.reshape(HUMANS, 3, 2), rng.uniform(0.8, 1.2, HUMANS)))
    return pool


def _crowd(b, scenes, pool, parallel, rng):
    crowd = Crowd(b, HUMANS, CrowdConfig(parallel=parallel))
    eps = [pool[i % len(pool)] for i in range(b)]
    crowd.reset(np.arange(b), [scenes[e[0]][1] for e in eps], [scenes[e[0]][2] for e in eps],
                [e[1] for e in eps], [e[2] for e in eps], rng)
    return crowd


def _python_loop_step(crowd: Crowd):
    """Baseline: the same ORCA called from Python for one sub-environment at a time."""
    cfg = crowd.cfg
    for e in range(crowd.num_envs):
        pref = crowd.velocities[e]  # stand-in preference; the cost is the per-env call, not the plan
        orca_step(crowd.positions[e], crowd.velocities[e], pref, cfg.human_radius, crowd.speeds[e],
                  crowd.mask[e], crowd._pack, cfg.orca, obstacle_index=crowd._set_index[e:e + 1])


def _rvo2_rate(scenes, pool, b, steps, rng):
    """agent-steps/s of RVO2 (C++) driven from Python, one simulator per sub-environment."""
    try:
        import pyrvo
    except ImportError:
        return None
    import time

    cfg = CrowdConfig()
    o = cfg.orca
    sims = []
    for i in range(b):
        s, wps, speeds = pool[i % len(pool)]
        sim = pyrvo.RVOSimulator(0.25, o.neighbor_dist, o.max_neighbors, o.time_horizon, o.time_horizon_obst,
                                 cfg.human_radius, 1.0)
        for poly in scenes[s][2].polygons():
            sim.add_obstacle([tuple(map(float, v)) for v in poly])
        sim.process_obstacles()
        for h in range(HUMANS):
            sim.add_agent(tuple(map(float, wps[h, 0])), o.neighbor_dist, o.max_neighbors, o.time_horizon,
                          o.time_horizon_obst, cfg.human_radius, float(speeds[h]), (0.0, 0.0))
        sims.append((sim, wps[:, 1], speeds))
    t0 = time.perf_counter()
    for _ in range(steps):
        for sim, goals, speeds in sims:
            for h in range(HUMANS):
                x, y = sim.get_agent_position(h).to_tuple()
                d = goals[h] - (x, y)
                n = max(float(np.hypot(*d)), 1e-9)
                sim.set_agent_pref_velocity(h, tuple(map(float, d / n * min(speeds[h], n / 0.25))))
            sim.do_step()
    return b * HUMANS * steps / (time.perf_counter() - t0)


def _open_crowd(batch: int, n: int, side: float, rng):
    """(pos, vel, pref): ``n`` agents per batch element uniform in a ``side`` x ``side`` m area, walking at random."""
    pos = rng.uniform(0.0, side, (batch, n, 2))
    ang = rng.uniform(0.0, 2 * np.pi, (batch, n))
    pref = np.stack([np.cos(ang), np.sin(ang)], -1) * rng.uniform(0.5, 1.5, (batch, n, 1))
    return pos, pref.copy(), pref


def _scan_and_grid_seconds(crowd, repeats: int) -> tuple[float, float]:
    """Median CPU seconds per orca_step with the scan and with the grid, the two alternating (drift hits both).

    CPU time of this process, not wall time: the kernel is single-threaded, so it is the work done, and
    other jobs on a shared machine slow neither side.
    """
    pos, vel, pref = crowd
    params = {s: OrcaParams(neighbor_search=s) for s in ("scan", "grid")}
    times = {s: [] for s in params}
    for _ in range(repeats + 1):  # the first round is warm-up
        for search, p in params.items():
            t0 = time.process_time()
            orca_step(pos, vel, pref, 0.3, 1.5, params=p)
            times[search].append(time.process_time() - t0)
    return statistics.median(times["scan"][1:]), statistics.median(times["grid"][1:])


def _rvo2_open_seconds(crowd, repeats: int) -> float | None:
    """Median seconds per RVO2 ``do_step`` (it moves the agents too) for the same crowd, through ``pyrvo``."""
    try:
        import pyrvo
    except ImportError:
        return None
    pos, _, pref = crowd
    o = OrcaParams()
    sim = pyrvo.RVOSimulator(o.time_step, o.neighbor_dist, o.max_neighbors, o.time_horizon, o.time_horizon_obst,
                             0.3, 1.5)
    for p, v in zip(pos[0], pref[0]):
        h = sim.add_agent(tuple(map(float, p)), o.neighbor_dist, o.max_neighbors, o.time_horizon,
                          o.time_horizon_obst, 0.3, 1.5, tuple(map(float, v)))
        sim.set_agent_pref_velocity(h, tuple(map(float, v)))
    return median_seconds(sim.do_step, repeats=repeats, warmup=1)


def _neighbor_search(quick: bool, rng) -> str:
    """The neighbour-search rows: grid against scan in an open area, and their crossover in batches."""
    repeats = 9 if quick else 31
    grid_from = grid_min_agents(OrcaParams().neighbor_search)  # the default's switch, in agent slots
    rows = []
    t_last = None
    for n in OPEN_SIZES:
        crowd = _open_crowd(1, n, OPEN_SIDE, rng)
        ts, tg = _scan_and_grid_seconds(crowd, repeats)
        rvo = _rvo2_open_seconds(crowd, repeats)
        default = "grid" if n >= grid_from else "scan"
        t_last = tg if default == "grid" else ts
        rows.append([n, f"{ts * 1e3:.3f}", f"{tg * 1e3:.3f}", f"{ts / tg:.2f}x", default,
                     f"{rvo * 1e3:.3f}" if rvo else "n/a"])
    density = OPEN_SIZES[-1] / OPEN_SIDE**2
    cross = []
    grid_faster = []
    for n in CROSSOVER_SIZES:
        crowd = _open_crowd(CROSSOVER_BATCH, n, float(np.sqrt(n / density)), rng)
        ts, tg = _scan_and_grid_seconds(crowd, max(3, repeats // 2))
        grid_faster.append(tg < ts)
        cross.append([n, f"{ts / CROSSOVER_BATCH * 1e6:.1f}", f"{tg / CROSSOVER_BATCH * 1e6:.1f}", f"{ts / tg:.2f}x",
                      "grid" if n >= grid_from else "scan"])
    # The crossover: the least N from which the grid was faster at every larger N as well.
    crossover = next((n for k, n in enumerate(CROSSOVER_SIZES) if all(grid_faster[k:])), None)
    verdict = "meets" if t_last * 1e3 <= NEIGHBOR_TARGET_MS else "misses"
    return "\n".join([
        "### ORCA neighbour search: grid against scan",
        "",
        f"One `orca_step` of N agents uniform in an open {OPEN_SIDE:.0f} x {OPEN_SIDE:.0f} m area (no obstacles, "
        "random preferred velocities, default `OrcaParams`), one batch element; median CPU ms per step "
        "(single-threaded), `neighbor_search=\"scan\"` and `\"grid\"` alternating in this run (the same neighbours "
        "and velocities, bit for bit). RVO2 C++ `do_step` via `pyrvo` where installed (wall time; n/a otherwise).",
        "",
        table(["N", "scan, ms/step", "grid, ms/step", "grid speed-up", "\"auto\" takes",
               "RVO2 via pyrvo, ms/step"], rows),
        "",
        f"Crossover: B = {CROSSOVER_BATCH} batch elements of N agents at the same density ({density:g} agents/m²); "
        "CPU µs per batch element.",
        "",
        table(["N", "scan, µs/element", "grid, µs/element", "grid speed-up", "\"auto\" takes"], cross),
        "",
        f"`neighbor_search=\"auto\"` (the default) takes the grid from {grid_from} agent slots; here the "
        f"grid was faster from N = {crossover if crossover else 'none of these'} on. "
        f"Target <= {NEIGHBOR_TARGET_MS} ms per step of {OPEN_SIZES[-1]:,} agents: the default {verdict} it "
        f"({t_last * 1e3:.3f} ms).",
    ])


def run(quick: bool) -> str:
    rng = np.random.default_rng(0)
    scenes = _scenes(quick)
    pool = _episodes(scenes, 3 if quick else 6, rng)
    sizes = (1, 16, 64) if quick else (1, 16, 64, 256)
    steps, repeats = (4, 3) if quick else (10, 9)
    rows = []
    rate64 = None
    for b in sizes:
        row = [b]
        for parallel in (False, True):
            crowd = _crowd(b, scenes, pool, parallel, rng)

            def block(crowd=crowd):
                for _ in range(steps):
                    crowd.step(0.25)

            t = median_seconds(block, repeats=repeats, warmup=1) / steps
            agents = int(crowd.mask.sum())
            rate = agents / t
            if b == 64 and not parallel:
                rate64 = rate
            walking = np.isin(crowd.phase[crowd.mask], (0, 2)).mean()
            row += [f"{t * 1e6:,.0f} µs", f"{rate:,.0f}"]
        crowd = _crowd(b, scenes, pool, False, rng)
        tb = median_seconds(lambda: _python_loop_step(crowd), repeats=max(1, repeats // 2), warmup=1)
        row += [f"{agents / tb:,.0f}", f"{walking:.0%}"]
        rvo = _rvo2_rate(scenes, pool, b, 2 if quick else 5, rng) if b <= 64 else None
        row.append(f"{rvo:,.0f}" if rvo else "n/a")
        rows.append(row)
    verts = ", ".join(f"{n} {s.n_vertices}" for n, _, s in scenes)
    verdict = "meets" if rate64 and rate64 >= TARGET else "misses"
    return "\n".join([
        "## ORCA crowd step (humans: plan + ORCA + move)",
        "",
        f"{HUMANS} humans per sub-environment walking start -> goal 1 -> goal 2 in procedural scenes "
        f"(ORCA obstacle vertices after RVO2's splits: {verts}); `Crowd.step` with the default "
        "`OrcaParams`. Baseline: the same ORCA called from Python once per sub-environment "
        "(`orca_step` per env); RVO2 C++ via `pyrvo` where installed (n/a otherwise).",
        "",
        table(["B", "step, 1 thread", "agent-steps/s, 1 thread", "step, numba threads", "agent-steps/s, threads",
               "baseline: per-env Python loop, agent-steps/s", "humans walking at end", "RVO2 via pyrvo, agent-steps/s"],
              rows),
        "",
        f"Target >= {TARGET:,} agent-steps/s at B = 64: single-threaded kernel {verdict} it "
        f"({rate64:,.0f}).",
        "",
        _neighbor_search(quick, rng),
    ])


if __name__ == "__main__":
    print(run(quick=True))

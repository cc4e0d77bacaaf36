"""ORCA + human behaviour step throughput (agent-steps/s) in furnished procedural scenes.

B sub-environments x 6 walking humans, each env on one of a few procedural
scenes (home / office / hall); one :meth:`Crowd.step` plans every human's
preferred velocity, runs ORCA against the other humans and the scene's
obstacle polygons, moves them and advances their schedules. The numba kernel
runs single-threaded (the default) and on numba's thread pool; the baseline is
the same ORCA driven from Python one sub-environment at a time
(:func:`orca_step` per env), and the RVO2 C++ library through ``pyrvo`` when
that is installed. Target: >= 1,000,000 agent-steps/s at B = 64.
"""

from __future__ import annotations

import numpy as np

from benchmarks.common import median_seconds, table
from falcon.sim.crowd.crowd import Crowd, CrowdConfig
from falcon.sim.navigation.navgrid import build_navgrid
from falcon.sim.crowd.obstacles import ObstacleSet, obstacles_for_navgrid
from falcon.sim.crowd.orca import orca_step
from falcon.sim.scenes.procedural import generate_scene

HUMANS = 6
TARGET = 1_000_000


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


def run(quick: bool) -> str:
    rng = np.random.default_rng(0)
    scenes = _scenes(quick)
    pool = _episodes(scenes, 3 if quick else 6, rng)
    sizes = (1, 16, 64) if quick else (1, 16, 64, 256)
    steps, repeats = (4, 3) if quick else (10, 5)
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
    ])


if __name__ == "__main__":
    print(run(quick=True))

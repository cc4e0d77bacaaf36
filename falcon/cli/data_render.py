"""``falcon-data render-episode``: one PNG of an episode run in the real env.

    falcon-data render-episode --dataset social-proc-home --split val (--episode N | --episode-id ID)
        [--policy astar|random] [--steps 500] [--frames 8] [--resolution 128] [--seed 0]
        [--num-scenes N --episodes-per-scene N] [--data-dir DIR] --out FILE.png

The episode (``--episode``: its position in the split, from 0; ``--episode-id``:
its ``episode_id``) is run by the chosen policy in a one-episode ``make_env``
env until it ends or ``--steps`` steps pass. The image shows the top-down
navigation grid with the robot's path (the depth frames' positions numbered on
it), every human's path, the goal and its success radius, the episode's SPEC §8
metrics, and a strip of ``--frames`` depth frames taken evenly over the episode.

Policies: ``astar`` is the A* baseline (oracle map, blind to humans, STOPs at the
goal); ``random`` draws FORWARD / TURN_LEFT / TURN_RIGHT uniformly (never STOP, so
the picture shows a wander rather than a four-step episode).
"""

from __future__ import annotations

import argparse
import io
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torchrl.envs.utils import step_mdp

from falcon import keys
from falcon.atomic import write_bytes
from falcon.cli.data_scenes import _non_negative_int, _positive_int
from falcon.envs.config import DATASETS, EnvConfig
from falcon.envs.make_env import make_env, make_world
from falcon.sim.robot import FORWARD, NUM_ACTIONS
from falcon.sim.simulator import SimWorld
from falcon.errors import FalconInputError
from falcon.runfiles import TABLE_METRICS

log = logging.getLogger(__name__)

POLICIES = ("astar", "random")


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``render-episode`` subcommand."""
    p = sub.add_parser("render-episode", help="run one episode and draw it (top-down paths + depth frames) as a PNG",
                       description="Run one episode of a dataset with a policy and write a PNG of it.")
    p.add_argument("--dataset", default="social-proc-home",
                   help=f"built-in dataset ({', '.join(DATASETS)}) or an episode file *.json.gz (default: social-proc-home)")
    p.add_argument("--split", default="val", help="split of a built-in dataset (default: val)")
    p.add_argument("--scenes-dir", default=None, help="folder the scene_id paths of an episode file are relative to")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--episode", type=_non_negative_int, help="position of the episode in the split, from 0")
    which.add_argument("--episode-id", help="episode_id of the episode")
    p.add_argument("--policy", choices=POLICIES, default="astar", help="astar (default) or random (never STOP)")
    p.add_argument("--steps", type=_positive_int, default=500, help="most steps to run (default: 500)")
    p.add_argument("--frames", type=_positive_int, default=8, help="depth frames in the strip (default: 8)")
    p.add_argument("--resolution", type=_positive_int, default=128, help="depth image side in pixels (default: 128)")
    p.add_argument("--seed", type=_non_negative_int, default=0, help="seed of the env and the random policy (default: 0)")
    p.add_argument("--num-scenes", type=_positive_int, default=None, help="built-in dataset size: scenes in the split")
    p.add_argument("--episodes-per-scene", type=_positive_int, default=None, help="built-in dataset size: episodes per scene")
    p.add_argument("--data-dir", default=None, help="cache folder of the built-in datasets")
    p.add_argument("--out", type=Path, required=True, help="PNG file to write")
    p.set_defaults(func=run_render_episode)


@dataclass
class EpisodeTrace:
    """What one rendered episode went through (T steps taken; index 0 is the reset state)."""

    episode_id: str
    scene_id: str
    goal: np.ndarray  # (2,) world
    poses: np.ndarray  # (T + 1, 3) robot x, y, yaw
    humans: np.ndarray  # (T + 1, M, 2) world positions
    human_mask: np.ndarray  # (M,) humans present in the episode
    depth: np.ndarray  # (T + 1, H, W) in [0, 1]
    metrics: dict  # SPEC §8 metrics at the last step
    human_contact: np.ndarray  # (T + 1,) bool, the step touched a human
    end: str  # why the episode ended: "STOP", "human collision", "max steps"


def _config(args) -> EnvConfig:
    extra = {k: v for k, v in (("num_scenes", args.num_scenes), ("episodes_per_scene", args.episodes_per_scene))
             if v is not None}
    return EnvConfig(dataset=args.dataset, split=args.split, scenes_dir=args.scenes_dir, data_dir=args.data_dir,
                     num_envs=1, resolution=args.resolution, max_steps=args.steps, episode_order="sequential",
                     renderer_threads=1, extra=extra).validate()


def _pick(world: SimWorld, args) -> int:
    n = len(world.episodes)
    if args.episode_id is None:
        if args.episode >= n:
            raise FalconInputError(f"episode {args.episode} is out of range; the split has episodes 0..{n - 1}",
                                   field="--episode")
        return args.episode
    ids = [e.episode_id for e in world.episodes]
    if args.episode_id not in ids:
        raise FalconInputError(f"no episode with id {args.episode_id!r}; ids run {ids[0]!r} .. {ids[-1]!r} ({n} in all)",
                               field="--episode-id")
    return ids.index(args.episode_id)


def one_episode_world(world: SimWorld, index: int) -> SimWorld:
    """A world holding only episode ``index`` and its scene."""
    k = int(world.episode_scene[index])
    return SimWorld.build([world.scene_ids[k]], [world.scenes[k]], [world.navgrids[k]], [world.obstacle_sets[k]],
                          [world.episodes[index]])


def record_episode(env, policy: str, steps: int, seed: int = 0) -> EpisodeTrace:
    """Run ``env`` (a one-env ``make_env`` env) from a reset until done or ``steps`` steps."""
    if policy == "astar":
        from falcon.baselines.astar import AStarPolicy

        act = AStarPolicy.from_env(env)
    else:
        gen = torch.Generator().manual_seed(seed)

        def act(td):
            td[keys.ACTION] = torch.randint(FORWARD, NUM_ACTIONS, env.batch_size, generator=gen)
            return td

    td = env.reset()
    states = [td]
    for _ in range(steps):
        td = env.step(act(td))
        states.append(td["next"])
        if td["next", "done"].any():
            break
        td = step_mdp(td)
    last = states[-1]
    if last["truncated"].any() or not last["done"].any():
        end = "max steps"
    else:
        end = "human collision" if last.get(keys.HUMAN_COLLISION).any() else "STOP"

    def get(key) -> np.ndarray:
        return np.stack([s.get(key)[0].numpy() for s in states])

    sim = env.base_env.sim
    ep = sim.world.episodes[int(sim.episode_index[0])]
    mask = get(keys.HUMAN_MASK).any(axis=0)
    metrics = {k: float(v) for k, v in states[-1][keys.EPISODE_METRICS][0].items()} if len(states) > 1 else {}
    return EpisodeTrace(episode_id=ep.episode_id, scene_id=ep.scene_id, goal=np.asarray(ep.goal, dtype=np.float64),
                        poses=get(keys.ROBOT_POSE).astype(np.float64), humans=get(keys.HUMAN_POS_WORLD).astype(np.float64),
                        human_mask=mask, depth=get(keys.DEPTH)[:, 0], metrics=metrics,
                        human_contact=get(keys.HUMAN_COLLISION).reshape(-1), end=end)


def frame_steps(num_states: int, frames: int) -> np.ndarray:
    """Indices of ``frames`` states spread evenly from the first to the last (fewer if the episode is short)."""
    return np.unique(np.linspace(0, num_states - 1, min(frames, num_states)).round().astype(int))


def draw_episode(trace: EpisodeTrace, grid, frames: int, policy: str, success_distance: float = 0.2) -> bytes:
    """The episode picture as PNG bytes (matplotlib, no display needed)."""
    import matplotlib
    from matplotlib.figure import (
        Figure,  # no pyplot: no GUI backend, no global figure state
    )
    from matplotlib.patches import Circle

    shown = frame_steps(len(trace.depth), frames)
    fig = Figure(figsize=(max(8.0, 1.6 * len(shown)), 9.0), dpi=100)
    gs = fig.add_gridspec(2, len(shown), height_ratios=[4.0, 1.0])
    ax = fig.add_subplot(gs[0, :])
    ny, nx = grid.navigable.shape
    extent = (grid.origin[0], grid.origin[0] + nx * grid.cell, grid.origin[1], grid.origin[1] + ny * grid.cell)
    # 0 obstacle, 1 free but too close for the robot's centre, 2 navigable
    ax.imshow(grid.free.astype(int) + grid.navigable.astype(int), origin="lower", extent=extent, cmap="Greys_r",
              vmin=-0.5, vmax=2.5, interpolation="nearest")
    colours = matplotlib.colormaps["tab10"]
    for m in np.flatnonzero(trace.human_mask):
        path = trace.humans[:, m]
        c = colours((m + 1) % 10)
        ax.plot(path[:, 0], path[:, 1], "-", color=c, lw=1.5, alpha=0.9, label=f"human {m}")
        ax.plot(*path[0], "o", color=c, ms=6)
        ax.plot(*path[-1], "s", color=c, ms=6)
    xy = trace.poses[:, :2]
    ax.plot(xy[:, 0], xy[:, 1], "-", color="tab:blue", lw=2.5, label="robot")
    ax.plot(*xy[0], "o", color="tab:blue", ms=9, label="robot start")
    ax.quiver(xy[-1, 0], xy[-1, 1], np.cos(trace.poses[-1, 2]), np.sin(trace.poses[-1, 2]), color="tab:blue",
              scale=20, width=0.006)
    hits = trace.human_contact
    if hits.any():
        ax.plot(xy[hits, 0], xy[hits, 1], "x", color="tab:red", ms=10, mew=2.5, label="human contact")
    for k, t in enumerate(shown):
        ax.annotate(str(k + 1), xy[t], xytext=(4, 4), textcoords="offset points", fontsize=8, color="navy")
    ax.add_patch(Circle(trace.goal, success_distance, fill=False, color="tab:red", lw=1.5))
    ax.plot(*trace.goal, "*", color="tab:red", ms=16, label="goal")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right", fontsize=8, framealpha=0.8)
    m = trace.metrics
    summary = "  ".join(f"{k} {m[k]:.2f}" for k in TABLE_METRICS if k in m)
    ax.set_title(f"episode {trace.episode_id} · {trace.scene_id} · {policy} · {len(trace.poses) - 1} steps, ended by {trace.end}\n"
                 f"{summary}  path {m.get('path_length', 0.0):.2f} m", fontsize=10)
    for k, t in enumerate(shown):
        a = fig.add_subplot(gs[1, k])
        a.imshow(trace.depth[t], cmap="viridis", vmin=0.0, vmax=1.0, interpolation="nearest")
        a.set_title(f"{k + 1}: t={t}" + (" (depth 0-10 m)" if k == 0 else ""), fontsize=8)
        a.axis("off")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def run_render_episode(args: argparse.Namespace) -> int:
    """Run the chosen episode and write its PNG."""
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise FalconInputError("the output must be a .png file", path=out, field="--out")
    if not out.parent.is_dir():
        raise FalconInputError("the folder does not exist", path=out.parent, field="--out")
    cfg = _config(args)
    world = make_world(cfg)
    index = _pick(world, args)
    env = make_env(cfg, world=one_episode_world(world, index), seed=args.seed)
    try:
        trace = record_episode(env, args.policy, args.steps, seed=args.seed)
    finally:
        env.base_env.sim.renderer.close()
    png = draw_episode(trace, env.base_env.sim.world.navgrids[0], args.frames, args.policy, cfg.success_distance)
    write_bytes(out, png)
    m = trace.metrics
    print(f"episode {trace.episode_id} ({trace.scene_id}): {len(trace.poses) - 1} steps, ended by {trace.end}, "
          f"success {m.get('success', 0.0):.0f}, SPL {m.get('spl', 0.0):.2f}, humans {int(trace.human_mask.sum())} "
          f"-> {out}")
    return 0

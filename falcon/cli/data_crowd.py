"""``falcon-data crowd-png``: one crowd episode in a procedural scene, drawn top-down.

    falcon-data crowd-png --family hall --seed 0 --out crowd.png [--episode-seed 0] [--steps 240]
        [--humans-see-robot false|orca [--robot-speed 1.0] [--robot-responsibility 0.5]]

Generates the procedural scene ``--family``/``--seed``, samples one episode on
it (humans by navigable area, SPEC §3), runs the ORCA crowd until every human
has finished (or ``--steps`` steps of ``--dt`` s) and writes a PNG: the free
floor and the ORCA obstacle polygons, each human's walked path, planned path,
start, goal 1, goal 2 and final disc, and the robot's start and goal.

With ``--humans-see-robot`` the robot walks its shortest path to its goal at
``--robot-speed`` (0: it stands at its start) and is drawn with its disc where
a human came closest; ``orca`` makes it an agent of the humans' ORCA
(``env.humans_see_robot``), ``false`` lets them walk through it (the same
scene and seeds show the difference).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

import numpy as np

from falcon.cli.data_scenes import _non_negative_int, _positive_int
from falcon.sim.config import HUMANS_SEE_ROBOT, SimConfig
from falcon.atomic import atomic_path
from falcon.errors import FalconInputError

log = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``crowd-png`` subcommand."""
    from falcon.sim.scenes.procedural import FAMILIES

    p = sub.add_parser("crowd-png", help="simulate one crowd episode in a procedural scene and draw it (PNG)",
                       description="Run the ORCA crowd for one sampled episode and write a top-down PNG.")
    p.add_argument("--family", choices=FAMILIES, default="hall", help="procedural scene family (default: hall)")
    p.add_argument("--seed", type=_non_negative_int, default=0, help="scene seed (default: 0)")
    p.add_argument("--episode-seed", type=_non_negative_int, default=0, help="episode and rest seed (default: 0)")
    p.add_argument("--steps", type=_positive_int, default=240, help="most steps to simulate (default: 240)")
    p.add_argument("--dt", type=float, default=0.25, help="step length in seconds (default: 0.25)")
    p.add_argument("--rest-max", type=float, default=3.0, help="longest rest at goal 1 in seconds (default: 3.0)")
    p.add_argument("--humans-see-robot", choices=HUMANS_SEE_ROBOT, default=None,
                   help="simulate the robot walking to its goal and draw it; orca: the humans avoid it "
                        "(env.humans_see_robot), false: they walk through it (default: no robot)")
    p.add_argument("--robot-speed", type=float, default=None,
                   help="robot speed along its path in m/s, 0 = standing at its start (default: the robot's 1.0)")
    p.add_argument("--robot-responsibility", type=float, default=SimConfig.robot_responsibility,
                   help="share of the avoiding a human takes on against the robot, in (0, 1] "
                        f"(env.robot_responsibility, default {SimConfig.robot_responsibility})")
    p.add_argument("--out", type=Path, required=True, help="PNG file to write")
    p.set_defaults(func=run_crowd_png)


def run_crowd_png(args: argparse.Namespace) -> int:
    """Generate, simulate, draw."""
    from falcon.sim.crowd.crowd import DONE, Crowd, CrowdConfig
    from falcon.sim.episodes.episode_sampler import sample_episodes
    from falcon.sim.navigation.navgrid import build_navgrid
    from falcon.sim.crowd.obstacles import ObstacleSet, obstacles_for_navgrid
    from falcon.sim.crowd.orca import OrcaParams
    from falcon.sim.scenes.procedural import generate_scene

    if args.out.suffix.lower() != ".png":
        raise FalconInputError("the image file must end in .png", path=args.out, field="--out")
    if not args.out.parent.is_dir():
        raise FalconInputError("the directory does not exist", path=args.out.parent, field="--out")
    if not (args.dt > 0 and args.rest_max >= 0):
        raise FalconInputError(f"need --dt > 0 and --rest-max >= 0, got {args.dt}, {args.rest_max}",
                               field="--dt/--rest-max")
    if not 0 < args.robot_responsibility <= 1:
        raise FalconInputError(f"invalid value {args.robot_responsibility}; accepted: a number in (0, 1]",
                               field="--robot-responsibility")
    from falcon.sim.robot import RobotConfig

    robot_speed = RobotConfig().speed if args.robot_speed is None else args.robot_speed
    if not robot_speed >= 0:
        raise FalconInputError(f"invalid value {robot_speed}; accepted: m/s >= 0", field="--robot-speed")
    scene = generate_scene(args.family, args.seed)
    grid = build_navgrid(scene)
    polygons = obstacles_for_navgrid(grid)
    obstacles = ObstacleSet.from_polygons(polygons)
    rng = np.random.default_rng(args.episode_seed)
    episode = sample_episodes(grid, scene.name, 1, rng)[0]
    robot = args.humans_see_robot is not None
    cfg = CrowdConfig(dt=args.dt, rest_range_s=(0.0, args.rest_max), orca=OrcaParams(time_step=args.dt),
                      avoid_robot=args.humans_see_robot == "orca", robot_radius=grid.robot_radius,
                      robot_responsibility=args.robot_responsibility)
    crowd = Crowd(1, max(6, len(episode.human_waypoints)), cfg)
    crowd.reset([0], [grid], [obstacles], [episode.human_waypoints], [episode.human_speeds], rng)
    n = int(crowd.mask[0].sum())
    track = _robot_track(grid, episode, robot_speed * args.dt, args.steps) if robot else None
    trail = [crowd.positions[0, :n].copy()]
    for k in range(args.steps):
        crowd.step(args.dt, robot_pos=track[k + 1][None] if robot else None)
        trail.append(crowd.positions[0, :n].copy())
        if (crowd.phase[0, :n] == DONE).all():
            break
    trail = np.stack(trail)  # (T, n, 2)
    gaps = _min_gap(trail, cfg.human_radius)
    title = (f"{scene.name}: {n} humans, {len(trail) - 1} steps ({(len(trail) - 1) * args.dt:.1f} s), "
             f"closest pair gap {gaps:.3f} m")
    if robot:
        track = track[: len(trail)]
        title += (f"; humans_see_robot={args.humans_see_robot}, closest human-robot gap "
                  f"{_robot_gap(trail, track, cfg.human_radius + grid.robot_radius):.3f} m")
    _draw(args.out, grid, polygons, crowd, trail, episode, cfg.human_radius, title, track, grid.robot_radius)
    log.info("wrote %s (%s)", args.out, title)
    print(f"{args.out}: {title}")
    return 0


def _robot_track(grid, episode, step: float, steps: int) -> np.ndarray:
    """``(steps + 1, 2)`` robot positions: ``step`` metres a step along its shortest path, then at its goal."""
    path = grid.shortest_path(episode.start, episode.goal)
    if len(path) == 0:
        path = np.stack([episode.start, episode.goal])
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=-1))])
    s = np.minimum(np.arange(steps + 1) * step, arc[-1])
    return np.stack([np.interp(s, arc, path[:, 0]), np.interp(s, arc, path[:, 1])], axis=-1)


def _robot_gap(trail: np.ndarray, track: np.ndarray, contact: float) -> float:
    """Smallest distance between the robot's disc and a human's over the episode (inf without humans)."""
    if trail.shape[1] == 0:
        return float("inf")
    return float(np.linalg.norm(trail - track[:, None], axis=-1).min() - contact)


def _min_gap(trail: np.ndarray, radius: float) -> float:
    """Smallest distance between two human discs over the episode (inf with fewer than two humans)."""
    n = trail.shape[1]
    if n < 2:
        return float("inf")
    d = np.linalg.norm(trail[:, :, None] - trail[:, None], axis=-1)
    d[:, np.arange(n), np.arange(n)] = np.inf
    return float(d.min() - 2 * radius)


def _draw(path: Path, grid, polygons, crowd, trail, episode, radius: float, title: str, track=None,
          robot_radius: float = 0.0) -> None:
    """Write the figure atomically (temporary file in the same folder, then rename)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    ny, nx = grid.shape
    extent = (grid.origin[0], grid.origin[0] + nx * grid.cell, grid.origin[1], grid.origin[1] + ny * grid.cell)
    shade = np.where(grid.navigable, 1.0, np.where(grid.free, 0.85, 0.55))
    aspect = (extent[3] - extent[2]) / max(extent[1] - extent[0], 1e-9)
    fig, ax = plt.subplots(figsize=(10, max(3.0, 10 * aspect) + 0.6), dpi=110)
    ax.imshow(shade, origin="lower", extent=extent, cmap="gray", vmin=0, vmax=1, interpolation="nearest")
    for poly in polygons:
        loop = np.vstack([poly, poly[:1]])
        ax.plot(loop[:, 0], loop[:, 1], color="#444444", lw=0.8)
    colours = plt.get_cmap("tab10")
    for h in range(trail.shape[1]):
        c = colours(h % 10)
        plan = crowd.planned_path(0, h)
        ax.plot(plan[:, 0], plan[:, 1], ls="--", lw=0.9, color=c, alpha=0.7)
        ax.plot(trail[:, h, 0], trail[:, h, 1], lw=2.0, color=c, label=f"human {h} ({crowd.speeds[0, h]:.2f} m/s, "
                f"rest {crowd.rest[0, h]:.1f} s)")
        start, g1, g2 = crowd.goals[0, h]
        ax.plot(*start, "o", color=c, ms=7, mec="black")
        ax.plot(*g1, "^", color=c, ms=9, mec="black")
        ax.plot(*g2, "*", color=c, ms=13, mec="black")
        ax.add_patch(Circle(trail[-1, h], radius, fill=False, color=c, lw=1.5))
    if track is not None:  # the robot's walk, and its disc and the nearest human's where they came closest
        ax.plot(track[:, 0], track[:, 1], color="black", lw=2.0, label="robot walked")
        if trail.shape[1]:
            d = np.linalg.norm(trail - track[:, None], axis=-1)
            t, h = np.unravel_index(np.argmin(d), d.shape)
            ax.add_patch(Circle(track[t], robot_radius, color="black", alpha=0.35, lw=0))
            ax.add_patch(Circle(trail[t, h], radius, color=colours(h % 10), alpha=0.35, lw=0))
    ax.plot(*episode.start, "s", color="black", ms=8, label="robot start")
    ax.plot(*episode.goal, "X", color="black", ms=10, label="robot goal")
    ax.set_title(title + "\n(o start, ^ goal 1, * goal 2; solid walked, dashed planned; circle = final disc)",
                 fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)

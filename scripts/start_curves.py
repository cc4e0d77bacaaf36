"""Scores a run's saved policies on validation episodes and draws the learning curves (RESULTS.md, [start]).

    python scripts/start_curves.py --run DAgger=outputs/pointnav_imitation/seed0 \
        --run "PPO from scratch=outputs/pointnav_pretrain/seed0" --episodes 50 --out outputs/start_curves \
        --png docs/start_curves.png

Each checkpoint is scored once with ``falcon-eval`` (human-free
``social-proc-home/val``, the first ``--episodes`` episodes, sampled actions by
default) into ``OUT/<label>/policy_UUUUUU/``; a checkpoint already scored there
is skipped, so an interrupted call continues. ``--minutes`` keeps only the
checkpoints saved within that much training time.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from falcon.cli.eval import parse_overrides, run
from falcon.reporting.checkpoint_curves import run_checkpoints, write_curves
from falcon.reporting.labels import saved_config
from falcon.runfiles import SUMMARY_FILE


def run_shape(run_dir: str | Path) -> str | None:
    """``tiny, 64x64``: the policy variant and depth resolution a run folder trained (None without its saved config)."""
    cfg = saved_config(run_dir)
    return None if cfg is None else f"{cfg['model']['variant']}, {cfg['env']['resolution']}x{cfg['env']['resolution']}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", action="append", required=True, metavar="LABEL=RUN_DIR", help="a training run folder")
    p.add_argument("--episodes", type=int, default=50, help="validation episodes per checkpoint (default %(default)s)")
    p.add_argument("--every", type=int, default=1, help="score every N-th checkpoint (the last always)")
    p.add_argument("--minutes", type=float, default=None, help="only checkpoints within this much training time")
    p.add_argument("--actions", default="sampled", choices=("sampled", "argmax"))
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--out", default="outputs/start_curves", help="folder of the per-checkpoint evaluations")
    p.add_argument("--png", default=None, help="where to write the figure (default OUT/start_curves.png)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    out = Path(args.out)
    series, shapes = {}, []
    for spec in args.run:
        label, _, run_dir = spec.partition("=")
        saved = run_checkpoints(run_dir)
        shapes.append(run_shape(run_dir))
        if args.minutes is not None:
            saved = [s for s in saved if s.wall_seconds <= 60 * args.minutes]
        chosen = [s for k, s in enumerate(saved) if k % args.every == 0 or k == len(saved) - 1]
        points = []
        for s in chosen:
            folder = out / label.replace(" ", "_") / s.path.stem
            if not (folder / SUMMARY_FILE).is_file():
                run(parse_overrides([f"policy={s.path}", "dataset=social-proc-home", "split=val", "env.humans=false",
                                     f"max_episodes={args.episodes}", f"num_envs={args.num_envs}",
                                     f"actions={args.actions}", "progress=false", f"out={folder}"]))
            metrics = json.loads((folder / SUMMARY_FILE).read_text())["metrics"]
            points.append((s, {k: v["mean"] for k, v in metrics.items() if isinstance(v, dict) and "mean" in v}))
            print(f"{label}: update {s.update}, {s.frames} frames, {s.wall_seconds / 60:.1f} min: "
                  f"success {points[-1][1]['success']:.3f}, spl {points[-1][1]['spl']:.3f}", flush=True)
        series[label] = points
    png = Path(args.png) if args.png else out / "start_curves.png"
    shown = "; ".join(dict.fromkeys(shape for shape in shapes if shape))
    title = (f"PointNav starts ({shown}): social-proc-home/val human-free, first {args.episodes} episodes, "
             f"{args.actions} actions")
    write_curves(png, series, title)
    print(f"wrote {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

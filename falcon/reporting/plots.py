"""``falcon-report plots RESULTS...``: figures (PNG) from ``falcon-eval`` runs.

- ``metric_bars.png``: Suc / SPL / STL / PSC / H-Coll per method, one panel per
  dataset block, bars at the mean over seeds with ± std error bars;
- ``success_vs_humans.png``: success rate against the number of humans in the
  episode, per method (episodes pooled over seeds; error bars: std over seeds);
- ``encounters.png``: a gallery of top-down episode maps for the classic
  encounters of the paper's Fig. 4 (person following, intersection, frontal
  approach; :mod:`falcon.evaluation.encounters`), one row per method, picked
  from runs evaluated with ``record=true`` (the closest approach that ended in
  success where there is one).

Every file is written atomically.
"""

from __future__ import annotations

import argparse
import io
import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from falcon.atomic import write_bytes as atomic_write_bytes  # noqa: E402
from falcon.errors import FalconInputError  # noqa: E402
from falcon.evaluation.encounters import KINDS, find_encounters  # noqa: E402
from falcon.runfiles import (EPISODES_FILE, TABLE_COLUMNS, TRAJECTORIES_FILE, read_episodes,  # noqa: E402
                             read_trajectories)
from falcon.reporting.table import RunScore, aggregate, block_title, load_run_scores  # noqa: E402

log = logging.getLogger(__name__)

KIND_TITLES = {"following": "person following", "intersection": "intersection", "frontal": "frontal approach"}


def _save(fig, path: str | Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def run_folder(run: RunScore) -> Path:
    p = Path(run.source)
    return p.parent if p.is_file() else p


def plot_metric_bars(table: dict, path: str | Path) -> Path:
    """Grouped bars (percent) of the Table I metrics per method, one panel per block of :func:`aggregate`."""
    blocks = list(table.items())
    fig, axes = plt.subplots(1, len(blocks), figsize=(6.5 * len(blocks), 4.2), squeeze=False)
    for ax, ((dataset, split), rows) in zip(axes[0], blocks):
        methods = list(rows)
        width = 0.8 / max(len(methods), 1)
        x = np.arange(len(TABLE_COLUMNS))
        for k, method in enumerate(methods):
            means = [rows[method][m].mean for m, _ in TABLE_COLUMNS]
            stds = [rows[method][m].std for m, _ in TABLE_COLUMNS]
            seeds = next(iter(rows[method].values())).seeds
            ax.bar(x + (k - (len(methods) - 1) / 2) * width, means, width, yerr=stds, capsize=3,
                   label=f"{method} ({seeds} seed{'s' if seeds != 1 else ''})")
        ax.set_xticks(x, [title for _, title in TABLE_COLUMNS])
        ax.set_ylim(0, 105)
        ax.set_ylabel("%")
        ax.set_title(block_title(dataset, split))
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=8)
    return _save(fig, path)


def plot_success_vs_humans(runs: list[RunScore], path: str | Path) -> Path:
    """Success rate (percent) against the episode's human count, per method, one panel per block."""
    blocks = list(aggregate(runs))  # table order
    fig, axes = plt.subplots(1, len(blocks), figsize=(6.5 * len(blocks), 4.2), squeeze=False)
    for ax, block in zip(axes[0], blocks):
        by_method: dict[str, list[list[dict]]] = {}
        for r in runs:
            if (r.dataset, r.split) == block:
                by_method.setdefault(r.method, []).append(read_episodes(run_folder(r) / EPISODES_FILE))
        for method, seeds in by_method.items():
            counts = sorted({int(e["human_count"]) for eps in seeds for e in eps})
            pooled, spread = [], []
            for c in counts:
                per_seed = [np.mean([e["success"] for e in eps if int(e["human_count"]) == c])
                            for eps in seeds if any(int(e["human_count"]) == c for e in eps)]
                group = [e["success"] for eps in seeds for e in eps if int(e["human_count"]) == c]
                pooled.append(100 * np.mean(group))
                spread.append(100 * np.std(per_seed, ddof=1) if len(per_seed) > 1 else 0.0)
            ax.errorbar(counts, pooled, yerr=spread, marker="o", capsize=3, label=method)
        ax.set_xlabel("humans in the episode")
        ax.set_ylabel("success (%)")
        ax.set_ylim(0, 105)
        ax.set_title(block_title(*block))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return _save(fig, path)


def pick_encounters(run: RunScore, dt: float = 0.25) -> dict[str, tuple[dict, dict, object]]:
    """``{kind: (episode record, track, Encounter)}``: per kind, the closest approach, successful ones first."""
    folder = run_folder(run)
    tracks = read_trajectories(folder / TRAJECTORIES_FILE)
    records = {int(r["episode_index"]): r for r in read_episodes(folder / EPISODES_FILE)}
    best: dict[str, tuple] = {}
    for idx, track in tracks.items():
        rec = records.get(idx)
        if rec is None:
            continue
        for enc in find_encounters(track["robot"], track["humans"], track["human_mask"], dt=dt):
            key = (-rec["success"], enc.distance)
            if enc.kind not in best or key < best[enc.kind][0]:
                best[enc.kind] = (key, rec, track, enc)
    return {kind: v[1:] for kind, v in best.items()}


def _draw_episode(ax, rec: dict, track: dict, enc, robot_radius: float = 0.25, human_radius: float = 0.3) -> None:
    if "map" in track:
        m, o, c = track["map"], track["map_origin"], float(track["map_cell"])
        ax.imshow(np.where(m, 1.0, 0.35), origin="lower", cmap="gray", vmin=0, vmax=1,
                  extent=[o[0], o[0] + m.shape[1] * c, o[1], o[1] + m.shape[0] * c])
    robot, humans, mask = track["robot"], track["humans"], track["human_mask"]
    for h in range(humans.shape[1]):
        if mask[:, h].any() and h != enc.human:
            pts = humans[mask[:, h], h]
            ax.plot(pts[:, 0], pts[:, 1], color="tab:orange", alpha=0.25, lw=1)
    pts = humans[mask[:, enc.human], enc.human]
    ax.plot(pts[:, 0], pts[:, 1], color="tab:orange", lw=2, label="human")
    ax.plot(robot[:, 0], robot[:, 1], color="tab:blue", lw=2, label="robot")
    ax.plot(*robot[0, :2], "o", color="tab:blue")
    ax.plot(*track["goal"], "*", color="tab:green", ms=14, label="goal")
    t = enc.step
    ax.add_patch(plt.Circle(robot[t, :2], robot_radius, color="tab:blue", alpha=0.5))
    ax.add_patch(plt.Circle(humans[t, enc.human], human_radius, color="tab:orange", alpha=0.5))
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(f"{KIND_TITLES[enc.kind]}: ep {rec.get('episode_id', rec['episode_index'])}, "
                 f"{'success' if rec['success'] else rec.get('end', 'fail')}, closest {enc.distance:.2f} m", fontsize=8)


def plot_encounter_gallery(runs: list[RunScore], path: str | Path) -> Path:
    """One row per method (its first run with ``trajectories.npz``), one column per encounter kind."""
    chosen: dict[str, RunScore] = {}
    for r in runs:
        if r.method not in chosen and (run_folder(r) / TRAJECTORIES_FILE).is_file():
            chosen[r.method] = r
    if not chosen:
        raise FalconInputError(f"no run here has {TRAJECTORIES_FILE}; evaluate with record=true for the gallery",
                               field="RESULTS")
    fig, axes = plt.subplots(len(chosen), len(KINDS), figsize=(4.5 * len(KINDS), 4.5 * len(chosen)), squeeze=False)
    legend = False
    for row, (method, run) in zip(axes, chosen.items()):
        picks = pick_encounters(run)
        for ax, kind in zip(row, KINDS):
            if kind in picks:
                _draw_episode(ax, *picks[kind])
                if not legend:
                    ax.legend(fontsize=7, loc="lower left")
                    legend = True
            else:
                ax.text(0.5, 0.5, f"no {KIND_TITLES[kind]} found", ha="center", va="center", transform=ax.transAxes)
                ax.set_xticks([])
                ax.set_yticks([])
            if kind == KINDS[0]:
                ax.set_ylabel(f"{method}\n{block_title(run.dataset, run.split)}", fontsize=9)
    return _save(fig, path)


def run_plots(args: argparse.Namespace) -> int:
    runs = load_run_scores(args.results)
    out = Path(args.out)
    written = [plot_metric_bars(aggregate(runs), out / "metric_bars.png"),
               plot_success_vs_humans(runs, out / "success_vs_humans.png")]
    if any((run_folder(r) / TRAJECTORIES_FILE).is_file() for r in runs):
        written.append(plot_encounter_gallery(runs, out / "encounters.png"))
    else:
        log.info("no %s in these runs: evaluate with record=true for the encounter gallery", TRAJECTORIES_FILE)
    for p in written:
        print(p)
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("plots", help="metric bars, success vs humans, encounter gallery (PNG) from falcon-eval runs",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("results", nargs="+", metavar="RESULTS", help="falcon-eval run folders, summary.json files or folders of runs")
    p.add_argument("--out", default="outputs/report", help="folder for the PNG files (default: %(default)s)")
    p.set_defaults(func=run_plots)

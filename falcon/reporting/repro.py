"""``falcon-report repro RESULTS``: the paper's Tables I and II, the learning curves and the SCP-term sizes.

Reads the folders a reproduction sweep leaves (``falcon-train -m repro=table2``,
:mod:`falcon.cli.train_export`) and the baselines' evaluations::

    RESULTS/table2/<name>/seed<k>/     run.json, curve.jsonl, eval/<dataset>_<split>/{summary.json, episodes.jsonl.gz}
    RESULTS/baselines/<astar|orca|start>/<dataset>_<split>/{summary.json, episodes.jsonl.gz}

Each cell is the mean over training seeds ± their standard deviation (the
spread of the seeds' own means), with a 95 % bootstrap interval over episodes
beside it: episodes drawn with replacement, the same draw for every seed (all
runs play the same episodes with the same crowds), 2,000 draws, percentiles.
Only finished runs (``done.json``) count. ``--write RESULTS.md`` replaces the
text between ``<!-- repro:begin -->`` and ``<!-- repro:end -->`` and writes the
curves' PNG; without it the tables are printed.
"""

from __future__ import annotations

import argparse
import gzip
import json
import logging
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from falcon.atomic import write_bytes, write_text
from falcon.errors import FalconInputError
from falcon.reporting.labels import row_label
from falcon.runfiles import EPISODES_FILE, SUMMARY_FILE, TABLE_COLUMNS, read_json

log = logging.getLogger(__name__)

BEGIN, END = "<!-- repro:begin -->", "<!-- repro:end -->"
BOOTSTRAP_DRAWS = 2000
DATASETS = ("social-proc-home_test", "social-proc-hall_test")
START = "PointNav start (tiny-64, not fine-tuned)"
TABLE_I = ("A*", "ORCA", START, "ablation_proximity", "ablation_pointnav", "ablation_falcon")
SEEING = ", humans see the robot"  # scripts/reproduce.py's oracles again under env.humans_see_robot=orca
# results/baselines/<folder>: scored once, seed 0
BASELINE_LABELS = {"astar": "A*", "orca": "ORCA", "start": START,
                   "astar_humans_see_robot": "A*" + SEEING, "orca_humans_see_robot": "ORCA" + SEEING}
ORACLES = ("A*", "ORCA", "A*" + SEEING, "ORCA" + SEEING)
TERMS = ("pointnav", "collision", "proximity", "trajectory")  # the SPEC §4 reward terms, episode sums


@dataclass
class Row:
    """One method: its label, place, and per seed the episode records of each evaluation."""

    key: str
    label: str
    table_row: int | None
    seeds: dict[int, dict[str, list[dict]]] = field(default_factory=dict)  # seed -> folder name -> records
    curves: dict[int, list[dict]] = field(default_factory=dict)  # seed -> curve.jsonl rows
    frames: set = field(default_factory=set)
    actions: set = field(default_factory=set)


def _records(folder: Path) -> list[dict]:
    gz, plain = folder / (EPISODES_FILE + ".gz"), folder / EPISODES_FILE
    if gz.is_file():
        text = gzip.decompress(gz.read_bytes()).decode()
    elif plain.is_file():
        text = plain.read_text()
    else:
        raise FalconInputError(f"no {EPISODES_FILE}(.gz) here", path=folder)
    try:
        records = [json.loads(line) for line in text.splitlines() if line.strip()]
    except json.JSONDecodeError as err:
        raise FalconInputError(f"not JSON lines ({err.msg})", path=folder) from None
    return sorted(records, key=lambda r: r["episode_index"])


def _evals(folder: Path, row: Row) -> dict[str, list[dict]]:
    out = {}
    for sub in sorted(p for p in folder.iterdir() if (p / SUMMARY_FILE).is_file()):
        out[sub.name] = _records(sub)
        row.actions.add(read_json(sub / SUMMARY_FILE)["meta"].get("actions", "?"))
    return out


def load_results(root: str | Path) -> dict[str, Row]:
    """Every finished run and baseline under ``root``, by row key (run name, or A* / ORCA)."""
    root = Path(root)
    if not root.is_dir():
        raise FalconInputError("no such folder; expected the results of falcon-train -m repro=table2", path=root)
    rows: dict[str, Row] = {}
    for done in sorted(root.glob("table2/*/seed*/done.json")):
        folder = done.parent
        info = read_json(folder / "run.json")
        name = info["name"]
        label = row_label(name, {"label": info.get("label"), "table_row": info.get("table_row")})
        row = rows.setdefault(name, Row(name, label.label, label.table_row))
        row.seeds[int(info["seed"])] = _evals(folder / "eval", row)
        row.frames.add(info.get("frames"))
        curve = folder / "curve.jsonl"
        if curve.is_file():
            row.curves[int(info["seed"])] = [json.loads(line) for line in curve.read_text().splitlines() if line]
    for policy, label in BASELINE_LABELS.items():
        folder = root / "baselines" / policy
        if folder.is_dir():
            row = rows.setdefault(label, Row(label, label, None))
            row.seeds[0] = _evals(folder, row)
    if not rows:
        raise FalconInputError("no finished run (table2/<name>/seed<k>/done.json) and no baseline here", path=root)
    return rows


def _matrix(row: Row, dataset: str, metric: str) -> np.ndarray | None:
    """(seeds, episodes) values of ``metric``; None when no seed has the dataset or the seeds' episodes differ."""
    per_seed = [recs[dataset] for recs in row.seeds.values() if dataset in recs]
    if not per_seed:
        return None
    ids = [r["episode_index"] for r in per_seed[0]]
    if any([r["episode_index"] for r in recs] != ids for recs in per_seed):
        raise FalconInputError(f"the seeds of {row.label!r} played different episodes of {dataset}", path=dataset)
    return np.array([[float(r.get(metric, np.nan)) for r in recs] for recs in per_seed])


def cell(values: np.ndarray, rng: np.random.Generator) -> tuple[float, float, float, float]:
    """Mean, std over seeds (0 for one), and the 95 % bootstrap interval over episodes, of (seeds, episodes) values."""
    seed_means = values.mean(axis=1)
    std = float(seed_means.std(ddof=1)) if len(seed_means) > 1 else 0.0
    n = values.shape[1]
    draws = rng.integers(0, n, size=(BOOTSTRAP_DRAWS, n))
    boot = values[:, draws].mean(axis=(0, 2))
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return float(values.mean()), std, float(lo), float(hi)


def _ordered(rows: dict[str, Row], keys=None) -> list[Row]:
    if keys is not None:
        return [rows[k] for k in keys if k in rows]
    chosen = list(rows.values())
    baselines = [r for r in chosen if r.key in BASELINE_LABELS.values()]
    runs = sorted((r for r in chosen if r not in baselines), key=lambda r: (r.table_row is None, r.table_row or 0, r.label))
    return baselines + runs


def table(rows: dict[str, Row], dataset: str, keys=None) -> str:
    """One markdown table: a line per method with Suc / SPL / STL / PSC / H-Coll in percent."""
    head = "| Method | " + " | ".join(label for _, label in TABLE_COLUMNS) + " | seeds | episodes |"
    lines = [head, "|---|" + "---|" * (len(TABLE_COLUMNS) + 2)]
    for row in _ordered(rows, keys):
        cells = []
        n_eps = n_seeds = 0
        for metric, _ in TABLE_COLUMNS:
            values = _matrix(row, dataset, metric)
            if values is None:
                break
            mean, std, lo, hi = cell(100 * values, np.random.default_rng(0))
            spread = f" ± {std:.1f}" if values.shape[0] > 1 else ""
            cells.append(f"{mean:.1f}{spread} [{lo:.1f}, {hi:.1f}]")
            n_seeds, n_eps = values.shape
        if cells:
            seeds = "oracle" if row.key in ORACLES else "-" if row.key == START else str(n_seeds)
            lines.append(f"| {row.label} | " + " | ".join(cells) + f" | {seeds} | {n_eps} |")
    return "\n".join(lines)


def scp_terms(rows: dict[str, Row], dataset: str, keys=("A*", START, "ablation_falcon", "ablation_falcon_scp50")) -> str:
    """Each reward term's mean episode sum (the penalties as logged, positive: subtracted) against R_pointnav's."""
    lines = ["| Method | R_pointnav | r_coll | r_prox | r_traj | social / R_pointnav |", "|---|---|---|---|---|---|"]
    for row in _ordered(rows, keys):
        sums = {t: _matrix(row, dataset, f"reward_{t}") for t in TERMS}
        if any(v is None or np.isnan(v).all() for v in sums.values()):
            continue
        means = {t: float(np.nanmean(v)) for t, v in sums.items()}
        social = means["collision"] + means["proximity"] + means["trajectory"]  # penalties, logged positive
        ratio = social / abs(means["pointnav"]) if means["pointnav"] else float("nan")
        lines.append(f"| {row.label} | {means['pointnav']:.3f} | {means['collision']:.4f} | {means['proximity']:.4f} | "
                     f"{means['trajectory']:.4f} | {100 * ratio:.2f} % |")
    return "\n".join(lines)


def paired_difference(after: Row, before: Row, dataset: str, metric: str,
                      rng: np.random.Generator) -> tuple[float, float, float] | None:
    """``after - before`` of ``metric`` on the same episodes (one seed each): mean and 95 % paired bootstrap interval."""
    a, b = _matrix(after, dataset, metric), _matrix(before, dataset, metric)
    if a is None or b is None or a.shape != b.shape or a.shape[0] != 1:
        return None
    ids_a = [r["episode_index"] for r in after.seeds[min(after.seeds)][dataset]]
    ids_b = [r["episode_index"] for r in before.seeds[min(before.seeds)][dataset]]
    if ids_a != ids_b:
        raise FalconInputError(f"{after.label!r} and {before.label!r} played different episodes of {dataset}",
                               path=dataset)
    diff = (a - b)[0]
    draws = rng.integers(0, len(diff), size=(BOOTSTRAP_DRAWS, len(diff)))
    lo, hi = np.percentile(diff[draws].mean(axis=1), [2.5, 97.5])
    return float(diff.mean()), float(lo), float(hi)


def seeing_table(rows: dict[str, Row], dataset: str) -> str:
    """A* and ORCA among blind humans against the same episodes with humans who see the robot."""
    lines = ["| Method | humans | " + " | ".join(label for _, label in TABLE_COLUMNS) + " | episodes |",
             "|---|---|" + "---|" * (len(TABLE_COLUMNS) + 1)]
    for oracle in ("A*", "ORCA"):
        blind, seeing = rows.get(oracle), rows.get(oracle + SEEING)
        if blind is None or seeing is None:
            continue
        for row, humans in ((blind, "blind to the robot"), (seeing, "see the robot")):
            cells, n_eps = [], 0
            for metric, _ in TABLE_COLUMNS:
                values = _matrix(row, dataset, metric)
                if values is None:
                    break
                mean, _, lo, hi = cell(100 * values, np.random.default_rng(0))
                cells.append(f"{mean:.1f} [{lo:.1f}, {hi:.1f}]")
                n_eps = values.shape[1]
            if len(cells) == len(TABLE_COLUMNS):
                lines.append(f"| {oracle} | {humans} | " + " | ".join(cells) + f" | {n_eps} |")
        diffs = [paired_difference(seeing, blind, dataset, metric, np.random.default_rng(0)) for metric, _ in TABLE_COLUMNS]
        if all(d is not None for d in diffs):
            lines.append(f"| {oracle} | seeing − blind (paired) | " + " | ".join(
                f"{100 * m:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}]" for m, lo, hi in diffs) + " | |")
    return "\n".join(lines) if len(lines) > 2 else ""


def plot_curves(rows: dict[str, Row], path: str | Path) -> Path:
    """PNG: val success and H-Coll (%) against frames, mean over seeds and the band of their min-max, per row."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for row in _ordered(rows):
        if not row.curves:
            continue
        frames = sorted(set.intersection(*({p["frames"] for p in c} for c in row.curves.values())))
        if not frames:
            continue
        for ax, metric in zip(axes, ("success", "h_coll"), strict=True):
            values = np.array([[next(100 * p[metric] for p in c if p["frames"] == f) for f in frames]
                               for c in row.curves.values()])
            x = np.array(frames) / 1e6
            line, = ax.plot(x, values.mean(0), marker="o", ms=3, label=f"{row.label} ({len(values)} seeds)")
            ax.fill_between(x, values.min(0), values.max(0), color=line.get_color(), alpha=0.12)
    for ax, name in zip(axes, ("val success (%)", "val H-Coll (%)"), strict=True):
        ax.set(xlabel="fine-tuning frames (M)", ylabel=name)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    episodes = {p["episodes"] for r in rows.values() for c in r.curves.values() for p in c}
    fig.suptitle(f"Fine-tuning from the shipped start: social-proc-home/val with humans, first {max(episodes, default=0)} "
                 "episodes, sampled actions; mean over seeds, band = min-max")
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return write_bytes(path, buf.getvalue())


def render(rows: dict[str, Row]) -> str:
    """The markdown block of RESULTS.md: Table I and II per test set, the SCP terms."""
    frames = sorted({f for r in rows.values() for f in r.frames if f})
    actions = sorted({a for r in rows.values() for a in r.actions} - {"oracle"})
    parts = [f"_Rendered by `falcon-report repro results --write RESULTS.md` from {sum(len(r.seeds) for r in rows.values() if r.frames)} "
             f"finished runs ({', '.join(f'{f:,}' for f in frames)} fine-tuning frames each; learned policies with "
             f"{' / '.join(actions) or '-'} actions, A* and ORCA oracle). Cells: mean ± std over training seeds "
             "[95 % bootstrap interval over episodes], in percent._"]
    for dataset in DATASETS:
        title = dataset.replace("_", "/")
        parts += [f"#### Table I, {title}", table(rows, dataset, TABLE_I),
                  f"#### Table II, {title}", table(rows, dataset, [START] + [r.key for r in _ordered(rows) if r.key not in BASELINE_LABELS.values()])]
    parts += ["#### The SCP terms against R_pointnav (social-proc-home/test, mean episode sums)",
              scp_terms(rows, "social-proc-home_test")]
    for dataset in DATASETS:
        seeing = seeing_table(rows, dataset)
        if seeing:
            parts += [f"#### Humans who see the robot (`env.humans_see_robot=orca`, default responsibility, no one distracted), "
                      f"{dataset.replace('_', '/')}", seeing]
    return "\n\n".join(parts)


def replace_block(text: str, block: str, path: Path) -> str:
    match = re.search(re.escape(BEGIN) + r".*?" + re.escape(END), text, flags=re.S)
    if match is None:
        raise FalconInputError(f"has no {BEGIN} ... {END} block to replace", path=path)
    return text[:match.start()] + f"{BEGIN}\n{block}\n{END}" + text[match.end():]


def run_repro(args: argparse.Namespace) -> int:
    rows = load_results(args.results)
    block = render(rows)
    if args.write:
        target = Path(args.write)
        if not target.is_file():
            raise FalconInputError("no such file", path=target)
        write_text(target, replace_block(target.read_text(), block, target))
        plot_curves(rows, args.png)
        log.info("wrote %s and %s", target, args.png)
    else:
        print(block)
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("repro", help="Tables I-II, curves and SCP terms from a reproduction sweep's results/",
                              description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("results", help="the results folder (table2/, baselines/)")
    p.add_argument("--write", default=None, metavar="RESULTS.md", help="replace the repro block of this file")
    p.add_argument("--png", default="docs/repro_curves.png", help="the curves' figure, with --write (default: %(default)s)")
    p.set_defaults(func=run_repro)

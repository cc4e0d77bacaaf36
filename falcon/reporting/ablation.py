"""``falcon-report ablation SWEEP_DIR``: SPEC Table II (mean ± std over seeds) and the SPL training curve.

A sweep folder (``falcon-train -m experiment=ablation/... seed=...``) holds
one run dir per (experiment, seed), each with ``summary.json`` and
``metrics.jsonl``. Each run contributes its validation metrics (the trained
policy's row of ``summary.json``) or, for a run without validation, the
mean of its training episodes over the last 10% of logged updates. Each
row's label and place come from its experiment YAML (``label``, ``table_row``;
:mod:`falcon.reporting.labels`), so rows follow Table II's order; the std is the sample std over seeds (0 for one seed).

The curve (paper Fig. 5) is the training SPL per update, smoothed with a
moving mean, averaged over seeds on a common frame grid, ± one std shaded.
"""

from __future__ import annotations

import argparse
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from falcon.atomic import atomic_path
from falcon.errors import FalconInputError
from falcon.reporting.labels import RowLabel, row_label, row_order, saved_config
from falcon.runfiles import METRICS_FILE, SUMMARY_FILE, TABLE_COLUMNS, number, read_json, read_metrics

log = logging.getLogger(__name__)

TABLE_FILE = "ablation_table.md"
CURVE_FILE = "ablation_spl_curve.png"


@dataclass
class Run:
    """One run dir of the sweep."""

    path: Path
    name: str
    seed: int
    metrics: dict[str, float]  # the table's metrics (fractions)
    source: str  # "validation" | "training"
    rows: list[dict] = field(default_factory=list)  # metrics.jsonl
    row: RowLabel | None = None  # its table row (label, place); None: the name, after the numbered rows


def _train_tail(rows: list[dict]) -> dict[str, float]:
    tail = rows[-max(1, len(rows) // 10):]
    out = {}
    for key, _ in TABLE_COLUMNS:
        values = [r[f"episode/{key}"] for r in tail if r.get(f"episode/{key}") is not None]
        if values:
            out[key] = float(np.mean(values))
    return out


def load_run(path: Path, source: str = "auto") -> Run | None:
    """The run in ``path`` (None when it has no ``summary.json`` or ``metrics.jsonl``)."""
    summary_path, metrics_path = path / SUMMARY_FILE, path / METRICS_FILE
    if not summary_path.is_file() and not metrics_path.is_file():
        return None
    rows = read_metrics(metrics_path) if metrics_path.is_file() else []
    summary = read_json(summary_path) if summary_path.is_file() else {}
    name, seed = summary.get("name"), summary.get("seed")
    saved = saved_config(path)
    if name is None and saved is not None:  # an unfinished run: its Hydra config names it
        name, seed = saved.get("name"), saved.get("seed", 0)
    if name is None:
        log.warning("skipping %s: neither summary.json nor .hydra/config.yaml names the experiment", path)
        return None
    validation = (summary.get("validation") or {}).get("policy")
    if source in ("auto", "validation") and validation:
        metrics, used = {k: number(validation[k]) for k, _ in TABLE_COLUMNS if k in validation}, "validation"
    elif source == "validation":
        log.warning("skipping %s: no validation metrics in summary.json", path)
        return None
    else:
        metrics, used = _train_tail(rows), "training"
    return Run(path=path, name=str(name), seed=int(seed or 0), metrics=metrics, source=used, rows=rows,
               row=row_label(str(name), summary, saved))


def find_runs(sweep_dir: str | os.PathLike, source: str = "auto") -> list[Run]:
    """Every run below ``sweep_dir`` (folders holding ``summary.json`` or ``metrics.jsonl``)."""
    root = Path(sweep_dir)
    if not root.is_dir():
        raise FalconInputError("not a folder; expected the sweep folder written by falcon-train -m", path=root)
    folders = sorted({p.parent for pattern in (SUMMARY_FILE, METRICS_FILE) for p in root.rglob(pattern)})
    runs = [run for folder in folders if (run := load_run(folder, source)) is not None]
    if not runs:
        raise FalconInputError("holds no training runs (no summary.json / metrics.jsonl below it)", path=root)
    return runs


def _rows(by_name: dict[str, list[Run]]) -> dict[str, RowLabel]:
    """Each experiment's row, in table order (a run's own row, else its name's)."""
    rows = {name: next((r.row for r in group if r.row is not None), None) or row_label(name)
            for name, group in by_name.items()}
    return {name: rows[name] for name in row_order(rows)}


def ablation_table(runs: list[Run]) -> str:
    """Table II as markdown: one row per experiment, percent mean ± std over seeds."""
    by_name: dict[str, list[Run]] = {}
    for run in runs:
        by_name.setdefault(run.name, []).append(run)
    header = "| method | seeds | " + " | ".join(label for _, label in TABLE_COLUMNS) + " |"
    lines = [header, "|---|---|" + "---|" * len(TABLE_COLUMNS)]
    for name, row in _rows(by_name).items():
        group = sorted(by_name[name], key=lambda r: r.seed)
        cells = []
        for key, _ in TABLE_COLUMNS:
            values = np.array([100.0 * r.metrics[key] for r in group if key in r.metrics])
            if len(values) == 0:
                cells.append("-")
                continue
            std = float(values.std(ddof=1)) if len(values) > 1 else 0.0
            cells.append(f"{values.mean():.2f} ± {std:.2f}")
        sources = sorted({r.source for r in group})
        label = row.label + ("" if sources == ["validation"] else f" ({'/'.join(sources)})")
        lines.append(f"| {label} | {len(group)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def smoothed_curve(rows: list[dict], key: str = "episode/spl", window: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """(frames, moving mean of ``key`` over ``window`` logged updates that have it)."""
    pairs = [(r["frames"], r[key]) for r in rows if r.get(key) is not None]
    if not pairs:
        return np.zeros(0), np.zeros(0)
    frames, values = (np.asarray(x, dtype=float) for x in zip(*pairs, strict=True))
    width = max(1, min(window, len(values)))
    smooth = np.convolve(values, np.ones(width) / width, mode="valid")
    return frames[width - 1:], smooth


def plot_spl_curves(runs: list[Run], path: str | os.PathLike, window: int = 10) -> Path:
    """Training SPL vs frames per experiment (mean ± std over seeds), written atomically as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=120)
    by_name: dict[str, list[Run]] = {}
    for run in runs:
        by_name.setdefault(run.name, []).append(run)
    for name, row in _rows(by_name).items():
        curves = [c for c in (smoothed_curve(r.rows, window=window) for r in by_name[name]) if len(c[0])]
        if not curves:
            continue
        end = min(c[0][-1] for c in curves)
        start = max(c[0][0] for c in curves)
        if end <= start:
            grid = curves[0][0]
            ys = np.stack([np.interp(grid, x, y) for x, y in curves])
        else:
            grid = np.linspace(start, end, 200)
            ys = np.stack([np.interp(grid, x, y) for x, y in curves])
        mean, std = 100 * ys.mean(0), 100 * ys.std(0)
        ax.plot(grid, mean, label=f"{row.label} (n={len(curves)})")
        ax.fill_between(grid, mean - std, mean + std, alpha=0.2)
    ax.set_xlabel("training frames")
    ax.set_ylabel(f"SPL (%), moving mean over {window} updates")
    ax.set_title("Training SPL (cf. paper Fig. 5)")
    ax.grid(alpha=0.3)
    if ax.lines:
        ax.legend(fontsize=8)
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, format="png", bbox_inches="tight")
    finally:
        plt.close(fig)
    return path


def run_ablation(args: argparse.Namespace) -> int:
    """The ``ablation`` subcommand: prints the table, writes it and the curve beside the sweep."""
    from falcon.atomic import write_text as atomic_write_text

    if args.window < 1:
        raise FalconInputError(f"must be >= 1, got {args.window}", field="--window")
    runs = find_runs(args.sweep_dir, source=args.source)
    out_dir = Path(args.out_dir) if args.out_dir else Path(args.sweep_dir)
    table = ablation_table(runs)
    atomic_write_text(out_dir / TABLE_FILE, table + "\n")
    curve = plot_spl_curves(runs, out_dir / CURVE_FILE, window=args.window)
    print(table)
    log.info("wrote %s and %s (%d runs)", out_dir / TABLE_FILE, curve, len(runs))
    return 0


def register(subparsers) -> None:
    """Adds ``ablation`` to ``falcon-report``."""
    parser = subparsers.add_parser("ablation", help="SPEC Table II (mean ± std over seeds) and the SPL training curve",
                                   description=__doc__.splitlines()[0])
    parser.add_argument("sweep_dir", help="the folder of a falcon-train -m sweep (or any folder above run dirs)")
    parser.add_argument("--source", choices=("auto", "validation", "training"), default="auto",
                        help="metrics per run: validation (summary.json), training (last 10%% of updates), "
                             "auto = validation where present")
    parser.add_argument("--window", type=int, default=10, help="moving-mean window of the SPL curve, in logged updates")
    parser.add_argument("--out-dir", default=None, help=f"where {TABLE_FILE} and {CURVE_FILE} go (default: SWEEP_DIR)")
    parser.set_defaults(func=run_ablation)

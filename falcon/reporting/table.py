"""``falcon-report table RESULTS...``: the paper's Table I from ``falcon-eval`` runs.

Each result is a run folder (or its ``summary.json``); a folder without one is
searched recursively for run folders. Runs are grouped into one block per
dataset and split (``social-proc-home`` test first, then ``social-proc-hall``,
the zero-shot set), methods as rows (A*, ORCA, then the others in the order
given), Suc / SPL / STL / PSC / H-Coll in percent as mean ± std over seeds (the
sample std of the per-seed means; 0 for one seed), and how the method acted
(``sampled`` or ``argmax`` for a learned policy, ``oracle`` for a baseline;
one method's runs must share it). Written as Markdown and CSV.

>>> runs = [RunScore("A*", "social-proc-home", "test", s, 50, {"success": v, "spl": v, "stl": v, "psc": 0.9,
...          "h_coll": 0.5}, "run") for s, v in ((0, 0.4), (1, 0.5))]
>>> print(to_markdown(aggregate(runs)).splitlines()[-1])
| A* | 45.00 ± 7.07 | 45.00 ± 7.07 | 45.00 ± 7.07 | 90.00 ± 0.00 | 50.00 ± 0.00 | 2 | 100 | oracle |
"""

from __future__ import annotations

import argparse
import csv
import io
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from falcon.atomic import write_text as atomic_write_text
from falcon.errors import FalconInputError
from falcon.runfiles import SUMMARY_FILE, TABLE_COLUMNS, number, read_eval_summary

log = logging.getLogger(__name__)

#: blocks in this order first; others follow sorted
DATASET_ORDER = ("social-proc-home", "social-proc-hall")
#: datasets no policy trains on (SPEC §10): their block is zero-shot
ZERO_SHOT = ("social-proc-hall",)
#: methods in this order first; others follow in the order given
METHOD_ORDER = ("A*", "ORCA")
TABLE_FILE = "table_i.md"
CSV_FILE = "table_i.csv"


@dataclass(frozen=True)
class RunScore:
    """The per-episode means of one evaluation run (fractions)."""

    method: str
    dataset: str
    split: str
    seed: int
    episodes: int
    metrics: dict  # metric name -> mean over episodes
    source: str  # where it was read from
    actions: str = "oracle"  # sampled | argmax (a learned policy's convention) | oracle (a baseline)


@dataclass
class Cell:
    mean: float  # percent
    std: float  # percent, sample std over seeds
    seeds: int
    episodes: int  # summed over seeds
    actions: str = "oracle"  # the method's evaluation convention


def load_run_scores(paths) -> list[RunScore]:
    """Every evaluation run under ``paths`` (run folders, ``summary.json`` files, or folders of runs)."""
    out = []
    for p in map(Path, paths):
        if p.is_file() or (p / SUMMARY_FILE).is_file():
            out.append(_score(p))
            continue
        if not p.is_dir():
            raise FalconInputError("no such file or folder; expected falcon-eval run folders or summary.json files", path=p)
        found = sorted(p.rglob(SUMMARY_FILE))
        runs = []
        for f in found:
            try:
                runs.append(_score(f))
            except FalconInputError as err:  # other summaries (training runs) live in such trees too
                log.info("skipping %s (%s)", f, err)
        if not runs:
            raise FalconInputError(f"no falcon-eval {SUMMARY_FILE} below this folder", path=p)
        out += runs
    return out


def _score(path: Path) -> RunScore:
    s = read_eval_summary(path)
    meta, metrics = s["meta"], s["metrics"]
    missing = [k for k, _ in TABLE_COLUMNS if k not in metrics]
    if missing:
        raise FalconInputError(f"lacks metrics {missing}", path=path, field="metrics")
    dataset = Path(str(meta["dataset"])).name.removesuffix(".json.gz")
    # (summaries written before falcon-eval had actions=: learned policies acted by argmax then)
    actions = meta.get("actions") or ("argmax" if meta.get("kind") == "checkpoint" else "oracle")
    return RunScore(str(meta["method"]), dataset, str(meta["split"]), int(meta["seed"]),
                    int(metrics["success"]["n"]), {k: number(metrics[k]["mean"]) for k, _ in TABLE_COLUMNS}, str(path),
                    str(actions))


def aggregate(runs: list[RunScore]) -> dict[tuple[str, str], dict[str, dict[str, Cell]]]:
    """``{(dataset, split): {method: {metric: Cell}}}`` in table order; one run per (block, method, seed)."""
    if not runs:
        raise FalconInputError("no runs to tabulate", field="RESULTS")
    seen: dict[tuple, str] = {}
    for r in runs:
        key = (r.dataset, r.split, r.method, r.seed)
        if key in seen:
            raise FalconInputError(f"two runs of {r.method} on {r.dataset}/{r.split} with seed {r.seed}: {seen[key]} "
                                   f"and {r.source}; give each (method, seed) once or set name=... when evaluating",
                                   path=r.source, field="meta.seed")
        seen[key] = r.source
    blocks = sorted({(r.dataset, r.split) for r in runs}, key=_block_key)
    given = list(dict.fromkeys(r.method for r in runs))
    methods = [m for m in METHOD_ORDER if m in given] + [m for m in given if m not in METHOD_ORDER]
    table = {}
    for block in blocks:
        rows = {}
        for method in methods:
            group = [r for r in runs if (r.dataset, r.split) == block and r.method == method]
            if not group:
                continue
            conventions = sorted({r.actions for r in group})
            if len(conventions) > 1:
                raise FalconInputError(f"{method} on {block[0]}/{block[1]} mixes runs evaluated with {conventions} "
                                       "actions; tabulate one convention (falcon-eval actions=...) per method",
                                       path=group[0].source, field="meta.actions")
            cells = {}
            for metric, _ in TABLE_COLUMNS:
                v = 100.0 * np.array([r.metrics[metric] for r in group])
                cells[metric] = Cell(float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else 0.0, len(group),
                                     sum(r.episodes for r in group), conventions[0])
            rows[method] = cells
        table[block] = rows
    return table


def _block_key(block: tuple[str, str]):
    dataset, split = block
    rank = DATASET_ORDER.index(dataset) if dataset in DATASET_ORDER else len(DATASET_ORDER)
    return rank, dataset, split


def block_title(dataset: str, split: str) -> str:
    return f"{dataset} / {split}" + (" (zero-shot)" if dataset in ZERO_SHOT else "")


def to_markdown(table: dict) -> str:
    """One Markdown table per block, under a ``###`` heading."""
    lines = []
    head = ["Method"] + [title for _, title in TABLE_COLUMNS] + ["seeds", "episodes", "actions"]
    for (dataset, split), rows in table.items():
        if lines:
            lines.append("")
        lines += [f"### {block_title(dataset, split)}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for method, cells in rows.items():
            first = next(iter(cells.values()))
            vals = [f"{cells[m].mean:.2f} ± {cells[m].std:.2f}" for m, _ in TABLE_COLUMNS]
            lines.append("| " + " | ".join([method] + vals + [str(first.seeds), str(first.episodes), first.actions])
                         + " |")
    return "\n".join(lines)


def to_csv(table: dict) -> str:
    """One row per (block, method): dataset, split, method, seeds, episodes, then each metric's mean and std (%)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["dataset", "split", "method", "seeds", "episodes", "actions"]
               + [f"{m}_{part}" for m, _ in TABLE_COLUMNS for part in ("mean", "std")])
    for (dataset, split), rows in table.items():
        for method, cells in rows.items():
            first = next(iter(cells.values()))
            w.writerow([dataset, split, method, first.seeds, first.episodes, first.actions]
                       + [f"{v:.4f}" for m, _ in TABLE_COLUMNS for v in (cells[m].mean, cells[m].std)])
    return buf.getvalue()


def run_table(args: argparse.Namespace) -> int:
    table = aggregate(load_run_scores(args.results))
    out = Path(args.out)
    md = to_markdown(table)
    atomic_write_text(out / TABLE_FILE, md + "\n")
    atomic_write_text(out / CSV_FILE, to_csv(table))
    print(md)
    log.info("wrote %s and %s", out / TABLE_FILE, out / CSV_FILE)
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("table", help="Table I (Suc/SPL/STL/PSC/H-Coll, mean ± std over seeds) from falcon-eval runs",
                              description=__doc__.split("\n\n>>>")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("results", nargs="+", metavar="RESULTS", help="falcon-eval run folders, summary.json files or folders of runs")
    p.add_argument("--out", default="outputs/report", help="folder for table_i.md and table_i.csv (default: %(default)s)")
    p.set_defaults(func=run_table)

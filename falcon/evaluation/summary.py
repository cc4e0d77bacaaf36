"""Summaries of per-episode records: mean, std and count of every SPEC §8 metric.

>>> recs = [{"success": 1.0, "spl": 0.8, "stl": 0.7, "psc": 1.0, "h_coll": 0.0, "path_length": 5.0,
...          "num_steps": 30, "human_count": 0},
...         {"success": 0.0, "spl": 0.0, "stl": 0.0, "psc": 0.5, "h_coll": 1.0, "path_length": 2.0,
...          "num_steps": 10, "human_count": 2}]
>>> s = summarize(recs, {"method": "A*"})
>>> s["metrics"]["success"]
{'mean': 0.5, 'std': 0.5, 'n': 2}
>>> sorted(s["by_human_count"])
['0', '2']
"""

from __future__ import annotations

import numpy as np

from falcon.errors import FalconInputError
from falcon.runfiles import EPISODE_METRICS, TABLE_COLUMNS, number


def _stats(values) -> dict:
    v = np.asarray(values, dtype=np.float64)
    return {"mean": float(v.mean()), "std": float(v.std()), "n": int(v.size)}


def summarize(records: list[dict], meta: dict) -> dict:
    """``{"meta", "metrics", "by_human_count"}``: mean and (population) std over episodes, n episodes."""
    if not records:
        raise FalconInputError("no episodes to summarise", field="episodes")
    missing = [m for m in EPISODE_METRICS if m not in records[0]]
    if missing:
        raise FalconInputError(f"episode records lack {missing}", field="episodes")
    metrics = {m: _stats([r[m] for r in records]) for m in EPISODE_METRICS}
    by_count: dict[str, dict] = {}
    counts = np.array([int(r.get("human_count", 0)) for r in records])
    for c in np.unique(counts):
        group = [r for r, k in zip(records, counts) if k == c]
        by_count[str(int(c))] = {m: _stats([r[m] for r in group]) for m in ("success", "spl", "psc", "h_coll")}
    return {"meta": dict(meta), "metrics": metrics, "by_human_count": by_count}


def format_summary(summary: dict) -> str:
    """A short Markdown table of one run: Table I columns in percent, then path length and steps."""
    meta, m = summary["meta"], summary["metrics"]
    n = m["success"]["n"]
    actions = f", {meta['actions']} actions" if meta.get("actions") not in (None, "oracle") else ""
    head = (f"{meta.get('method', '?')} on {meta.get('dataset', '?')}/{meta.get('split', '?')} "
            f"(seed {meta.get('seed', '?')}, {n} episodes{actions})")
    cols = [title for _, title in TABLE_COLUMNS] + ["path (m)", "steps"]
    cells = [f"{100 * number(m[k]['mean']):.2f} ± {100 * number(m[k]['std']):.2f}" for k, _ in TABLE_COLUMNS]
    cells += [f"{number(m['path_length']['mean']):.2f}", f"{number(m['num_steps']['mean']):.1f}"]
    return "\n".join([head, "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols), "| " + " | ".join(cells) + " |"])

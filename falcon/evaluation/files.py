"""The result folder of one evaluation run (the formats themselves: :mod:`falcon.runfiles`).

A run folder holds ``episodes.jsonl`` (one record per episode, sorted by
episode index), ``summary.json`` (:func:`falcon.evaluation.summary.summarize`)
and, with ``record=true``, ``trajectories.npz``; each file is written
atomically, in strict JSON where it is JSON.
"""

from __future__ import annotations

import os
from pathlib import Path

from falcon.runfiles import (EPISODES_FILE, SUMMARY_FILE, TRAJECTORIES_FILE, write_episodes, write_json,
                             write_trajectories)


def write_results(out: str | os.PathLike, records: list[dict], summary: dict, tracks: dict | None = None) -> list[Path]:
    """Writes the run folder ``out``; returns the files written."""
    out = Path(out)
    written = [write_episodes(out / EPISODES_FILE, records), write_json(out / SUMMARY_FILE, summary)]
    if tracks is not None:
        written.append(write_trajectories(out / TRAJECTORIES_FILE, tracks))
    return written

"""Result files of an evaluation run, written atomically (temporary file in the same folder + ``os.replace``).

A run folder holds:

- ``episodes.jsonl``: one JSON object per episode (SPEC §8 metrics, episode id,
  human count, ...), sorted by episode index;
- ``summary.json``: ``meta`` (method, dataset, split, seed, ...), ``metrics``
  (``mean``, ``std``, ``n`` of each metric over episodes) and ``by_human_count``;
- ``trajectories.npz`` (optional): robot and human tracks with a map crop per episode.
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np

from falcon.atomic import write_bytes as atomic_write_bytes
from falcon.atomic import write_text as atomic_write_text
from falcon.errors import FalconInputError

EPISODES_FILE = "episodes.jsonl"
SUMMARY_FILE = "summary.json"
TRAJECTORIES_FILE = "trajectories.npz"




def write_episodes(path: str | os.PathLike, records: list[dict]) -> Path:
    """One JSON object per line."""
    return atomic_write_text(path, "".join(json.dumps(r, sort_keys=True) + "\n" for r in records))


def write_json(path: str | os.PathLike, obj: dict) -> Path:
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def write_trajectories(path: str | os.PathLike, tracks: dict[int, dict[str, np.ndarray]]) -> Path:
    """``tracks[episode_index][name]`` arrays into one compressed ``.npz`` (keys ``"<index>/<name>"``)."""
    flat = {f"{idx}/{name}": np.asarray(arr) for idx, track in tracks.items() for name, arr in track.items()}
    buf = io.BytesIO()
    np.savez_compressed(buf, **flat)
    return atomic_write_bytes(path, buf.getvalue())


def read_trajectories(path: str | os.PathLike) -> dict[int, dict[str, np.ndarray]]:
    """Inverse of :func:`write_trajectories`."""
    path = Path(path)
    if not path.is_file():
        raise FalconInputError("no trajectories file; run falcon-eval with record=true", path=path)
    out: dict[int, dict[str, np.ndarray]] = {}
    with np.load(path, allow_pickle=False) as data:
        for key in data.files:
            idx, name = key.split("/", 1)
            out.setdefault(int(idx), {})[name] = data[key]
    return out


def read_episodes(path: str | os.PathLike) -> list[dict]:
    path = Path(path)
    if not path.is_file():
        raise FalconInputError(f"no {EPISODES_FILE} here; expected a falcon-eval run folder", path=path)
    records = []
    with open(path) as f:
        for n, line in enumerate(f, 1):
            if line.strip():
                try:
                    records.append(json.loads(line))
                except json.JSONDecodeError as err:
                    raise FalconInputError(f"line {n} is not JSON ({err.msg})", path=path) from None
    return records


def read_summary(path: str | os.PathLike) -> dict:
    """A ``summary.json`` (or the one inside a run folder), checked for the fields reports need."""
    path = Path(path)
    if path.is_dir():
        path = path / SUMMARY_FILE
    if not path.is_file():
        raise FalconInputError(f"no such file; expected a falcon-eval {SUMMARY_FILE} or its run folder", path=path)
    try:
        summary = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise FalconInputError(f"not valid JSON ({err.msg}, line {err.lineno})", path=path) from None
    for field in ("meta", "metrics"):
        if not isinstance(summary.get(field), dict):
            raise FalconInputError("missing or not an object; not a falcon-eval summary", path=path, field=field)
    for field in ("method", "dataset", "split", "seed"):
        if field not in summary["meta"]:
            raise FalconInputError("missing; not a falcon-eval summary", path=path, field=f"meta.{field}")
    return summary

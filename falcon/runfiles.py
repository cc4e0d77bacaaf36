"""The files a run leaves behind, their names, columns, writers and readers.

Training (``falcon-train``), evaluation (``falcon-eval``) and reporting
(``falcon-report``) share these formats; this module sits below all three
(it imports only the simulator's metric names, ``falcon.atomic`` and
``falcon.errors``).

A training run folder holds ``metrics.jsonl`` (one JSON object per logged
update: ``update``, ``frames`` and every scalar) and ``summary.json`` (the
run's counters, last training episodes and validation). An evaluation run
folder holds ``episodes.jsonl`` (one JSON object per episode: the SPEC §8
metrics, episode id, human count, ...), ``summary.json`` (``meta``, then
``metrics`` and ``by_human_count``: ``mean``, ``std``, ``n`` of each metric)
and, when recorded, ``trajectories.npz`` (robot and human tracks with a map
crop per episode).

Every JSON file is strict JSON (RFC 8259): a NaN or infinite number is
written as ``null``, never as the ``NaN`` / ``Infinity`` tokens that other
parsers refuse, and readers take ``null`` where a number may be missing
(:func:`number` turns it back into NaN). Every file is written atomically.

>>> dumps({"spl": float("nan"), "n": 3})
'{"n": 3, "spl": null}'
"""

from __future__ import annotations

import io
import json
import math
import os
from pathlib import Path

import numpy as np

from falcon.atomic import write_bytes as atomic_write_bytes
from falcon.atomic import write_text as atomic_write_text
from falcon.errors import FalconInputError
from falcon.sim.metrics import METRICS as EPISODE_METRICS

__all__ = ["METRICS_FILE", "SUMMARY_FILE", "EPISODES_FILE", "TRAJECTORIES_FILE", "EPISODE_METRICS", "TABLE_COLUMNS",
           "TABLE_METRICS", "dumps", "number", "write_json", "read_json", "write_episodes", "read_episodes",
           "read_eval_summary", "metrics_line", "read_metrics", "training_seconds", "truncate_metrics", "write_trajectories",
           "read_trajectories"]

METRICS_FILE = "metrics.jsonl"  # training: one row per logged update
SUMMARY_FILE = "summary.json"  # training and evaluation: the run's summary
EPISODES_FILE = "episodes.jsonl"  # evaluation: one record per episode
TRAJECTORIES_FILE = "trajectories.npz"  # evaluation with record=true: tracks per episode

#: the paper's Table I columns, in its order: (metric name, column title); shown in percent
TABLE_COLUMNS = (("success", "Suc"), ("spl", "SPL"), ("stl", "STL"), ("psc", "PSC"), ("h_coll", "H-Coll"))
TABLE_METRICS = tuple(name for name, _ in TABLE_COLUMNS)


def _finite(obj):
    """``obj`` with every non-finite float replaced by None (dicts, lists and tuples walked)."""
    if isinstance(obj, float):  # (numpy's float64 is a float)
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def dumps(obj, sort_keys: bool = True, **kwargs) -> str:
    """``json.dumps`` writing strict JSON: NaN and ±inf become ``null``."""
    return json.dumps(_finite(obj), allow_nan=False, sort_keys=sort_keys, **kwargs)


def number(value) -> float:
    """A number read from a run file as a float; ``null`` (a NaN or infinity when written) becomes NaN."""
    return math.nan if value is None else float(value)


def write_json(path: str | os.PathLike, obj: dict) -> Path:
    """One JSON object (indented), atomically; e.g. ``summary.json``."""
    return atomic_write_text(path, dumps(obj, indent=2) + "\n")


def read_json(path: str | os.PathLike) -> dict:
    """The JSON object in ``path``; a file that is not one raises :class:`FalconInputError`."""
    path = Path(path)
    try:
        obj = json.loads(path.read_text())
    except OSError as err:
        raise FalconInputError(f"cannot read ({err.strerror})", path=path) from None
    except json.JSONDecodeError as err:
        raise FalconInputError(f"not valid JSON ({err.msg}, line {err.lineno})", path=path) from None
    if not isinstance(obj, dict):
        raise FalconInputError(f"holds a JSON {type(obj).__name__}, expected an object", path=path)
    return obj


def write_episodes(path: str | os.PathLike, records: list[dict]) -> Path:
    """``episodes.jsonl``: one JSON object per line, atomically."""
    return atomic_write_text(path, "".join(dumps(r) + "\n" for r in records))


def read_episodes(path: str | os.PathLike) -> list[dict]:
    """The records of an ``episodes.jsonl``."""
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


def read_eval_summary(path: str | os.PathLike) -> dict:
    """A falcon-eval ``summary.json`` (or the one inside a run folder), checked for the fields reports need."""
    path = Path(path)
    if path.is_dir():
        path = path / SUMMARY_FILE
    if not path.is_file():
        raise FalconInputError(f"no such file; expected a falcon-eval {SUMMARY_FILE} or its run folder", path=path)
    summary = read_json(path)
    for field in ("meta", "metrics"):
        if not isinstance(summary.get(field), dict):
            raise FalconInputError("missing or not an object; not a falcon-eval summary", path=path, field=field)
    for field in ("method", "dataset", "split", "seed"):
        if field not in summary["meta"]:
            raise FalconInputError("missing; not a falcon-eval summary", path=path, field=f"meta.{field}")
    return summary


def metrics_line(row: dict) -> str:
    """One ``metrics.jsonl`` line (with its newline), keys in the row's order (``update``, ``frames`` first)."""
    return dumps(row, sort_keys=False) + "\n"


def read_metrics(path: str | os.PathLike) -> list[dict]:
    """The rows of a ``metrics.jsonl`` file (a torn last line, from a killed process, is ignored)."""
    rows = []
    with open(path) as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                break
    return rows


def training_seconds(rows: list[dict]) -> list[float]:
    """The training time up to each ``metrics.jsonl`` row: the running sum of each update's ``frames / fps/total``.

    It is the run's own time over all its segments (a resumed run's rows continue its first
    segment's), without start-up, validation or the time a run lay interrupted.
    """
    out, total, previous = [], 0.0, 0
    for row in rows:
        frames = int(row["frames"])
        fps = row.get("fps/total")
        if fps:
            total += (frames - previous) / float(fps)
        previous = frames
        out.append(total)
    return out


def truncate_metrics(path: str | os.PathLike, last_update: int) -> None:
    """Drops the rows of ``metrics.jsonl`` after ``last_update`` (a resumed run's record has no duplicates)."""
    rows = [r for r in read_metrics(path) if r.get("update", 0) <= last_update]
    atomic_write_text(path, "".join(metrics_line(r) for r in rows))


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

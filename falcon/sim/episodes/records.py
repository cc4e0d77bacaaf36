"""Reading the raw records of an episode file and checking every field's type and range.

An episode file may come from anywhere, so nothing in it is trusted: the file
is decompressed up to :data:`MAX_EPISODE_FILE_BYTES`, and each record's fields
are checked for type and range here, before any scene is opened. A failure is
one :class:`~falcon.errors.FalconInputError` line naming the file, the episode,
the field, the value and what is accepted. The checks that need the scene (a
point on the floor, on one navigable island) are in
:mod:`falcon.sim.episodes.episodes`.
"""

from __future__ import annotations

import gzip
import json
import math
import reprlib
import zlib
from pathlib import Path

import numpy as np

from falcon.errors import FalconInputError

# Largest decompressed episode file (bytes). Habitat's largest PointNav files hold
# ~70 k episodes per scene (~30 MB); the limit leaves room while bounding a gzip bomb.
MAX_EPISODE_FILE_BYTES = 256 * 2**20
# A rotation is accepted when its norm is within this of 1 (files store rounded floats).
QUATERNION_TOLERANCE = 1e-2
# Accepted human speeds (m/s), lower bound excluded: a walk to a jog. The sampler
# writes U(0.8, 1.2) x robot speed (SPEC §3), 0.8–1.2 m/s for the default robot.
HUMAN_SPEED_LIMITS = (0.0, 3.0)
DEFAULT_GOAL_RADIUS = 0.2  # m, a goal without a radius (Habitat's PointNav success distance)

_brief = reprlib.Repr()  # values in messages: a huge or deep value stays one short line
_brief.maxlevel, _brief.maxlist, _brief.maxdict, _brief.maxstring, _brief.maxother = 3, 6, 6, 60, 60
BRIEF_CHARS = 160  # longest value quoted in an error message


def brief(value) -> str:
    """A short one-line repr of a value read from a file."""
    text = _brief.repr(value)
    return text if len(text) <= BRIEF_CHARS else text[: BRIEF_CHARS - 3] + "..."


def is_number(value) -> bool:
    """A JSON number (int or float, not bool)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def is_finite(value) -> bool:
    """A finite JSON number; an int too large for a float is not."""
    try:
        return is_number(value) and math.isfinite(value)
    except OverflowError:
        return False


def _read_gzip_json(path: Path) -> list:
    if path.exists() and not path.is_file():  # a folder, or a FIFO that would block the read
        raise FalconInputError("not a regular file; accepted: a gzip JSON episode file (*.json.gz)", path=path)
    try:
        with gzip.open(path, "rb") as f:
            data = f.read(MAX_EPISODE_FILE_BYTES + 1)
    except FileNotFoundError as err:
        raise FalconInputError("episode file not found", path=path) from err
    except (OSError, EOFError, zlib.error) as err:
        raise FalconInputError(f"not a gzip JSON episode file ({type(err).__name__}: {err})", path=path) from err
    if len(data) > MAX_EPISODE_FILE_BYTES:
        raise FalconInputError(
            f"decompresses to more than {MAX_EPISODE_FILE_BYTES // 2**20} MiB, the limit for one episode file "
            "(MAX_EPISODE_FILE_BYTES); split it into per-scene files in a content/ folder beside an empty split file",
            path=path)
    try:
        obj = json.loads(data)
    except (ValueError, RecursionError) as err:  # ValueError: bad JSON or UTF-8, an int of > 4300 digits
        first = str(err).splitlines()[0] if str(err) else ""
        raise FalconInputError(f"not a gzip JSON episode file ({type(err).__name__}: {first[:200]})",
                               path=path) from None
    if not isinstance(obj, dict) or not isinstance(obj.get("episodes"), list):
        raise FalconInputError('expected a JSON object with an "episodes" list', path=path, field="episodes")
    return obj["episodes"]


def read_episode_records(path) -> list[tuple[Path, int, dict]]:
    """``(file, index, record)`` for every episode of a split file, following ``content/`` when it is empty.

    Raises :class:`FalconInputError` naming the file when there is no episode at all.
    """
    path = Path(path)
    records = _read_gzip_json(path)
    if records:
        return [(path, k, r) for k, r in enumerate(records)]
    content = path.parent / "content"
    files = sorted(content.glob("*.json.gz")) if content.is_dir() else []
    out = [(f, k, r) for f in files for k, r in enumerate(_read_gzip_json(f))]
    if not out:
        where = (f"and the {len(files)} file(s) in {content} hold none" if files
                 else f"and there is no {content}/*.json.gz")
        raise FalconInputError(f'no episodes: the "episodes" list is empty {where}; accepted: at least one episode',
                               path=path, field="episodes")
    return out


class Record:
    """Typed, range-checked access to one raw episode record; every failure names file, episode and field."""

    def __init__(self, path: Path, index: int, raw):
        self.path, self.index = path, index
        if not isinstance(raw, dict):
            raise FalconInputError(f"episode #{index}: expected a JSON object, got {brief(raw)}",
                                   path=path, field=f"episodes[{index}]")
        self.raw = raw
        self.id = "?"
        eid = self.get(raw, "episode_id", (str, int))
        self.id = str(eid)

    @property
    def label(self) -> str:
        return f"episode {brief(self.id)} (#{self.index})"

    def error(self, name: str, message: str) -> FalconInputError:
        return FalconInputError(f"{self.label}: {message}", path=self.path, field=name)

    def get(self, obj: dict, name: str, types, where: str = "", default=...):
        if name not in obj:
            if default is not ...:
                return default
            raise self.error(where + name, "missing")
        value = obj[name]
        if not isinstance(value, types) or isinstance(value, bool):
            accepted = " or ".join(t.__name__ for t in (types if isinstance(types, tuple) else (types,)))
            raise self.error(where + name, f"expected {accepted}, got {brief(value)}")
        return value

    def number(self, obj: dict, name: str, where: str = "", *, low: float = -math.inf, high: float = math.inf,
               low_open: bool = False, default=..., null_ok: bool = False, unit: str = ""):
        """A finite number in ``[low, high]`` (``(low, high]`` with ``low_open``) as a float.

        ``default``: returned when the field is absent (and when it is null, with ``null_ok``).
        """
        if default is not ... and (name not in obj or (null_ok and obj[name] is None)):
            return default
        if name not in obj:
            raise self.error(where + name, "missing")
        value = obj[name]
        if not (is_finite(value) and (value > low if low_open else value >= low) and value <= high):
            accepted = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if math.isinf(high) else ']'}"
            raise self.error(where + name, f"got {brief(value)}; accepted: a finite number in {accepted}{unit}")
        return float(value)

    def count(self, obj: dict, name: str, where: str = "", default=...) -> int:
        value = self.get(obj, name, int, where, default)
        if value < 0:
            raise self.error(where + name, f"got {value}; accepted: an integer >= 0")
        return value

    def vector(self, obj: dict, name: str, n: int, where: str = "", default=...) -> np.ndarray:
        value = self.get(obj, name, list, where, default)
        if value is default:
            return value
        if len(value) != n or not all(is_finite(v) for v in value):
            raise self.error(where + name, f"expected a list of {n} finite numbers, got {brief(value)}")
        return np.asarray(value, dtype=np.float64)

    def unit_quaternion(self, obj: dict, name: str, where: str = "", default=...):
        q = self.vector(obj, name, 4, where, default)
        with np.errstate(over="ignore"):  # a norm past 1e308 is inf: refused below
            norm = np.linalg.norm(q) if q is not None else 1.0
        if not abs(norm - 1.0) <= QUATERNION_TOLERANCE:
            raise self.error(where + name, f"got {q.tolist()}; accepted: a unit quaternion [x, y, z, w] "
                                           f"(norm 1 +- {QUATERNION_TOLERANCE})")
        return q


def parse_record(path: Path, index: int, raw) -> dict:
    """Check the fields, types and ranges of one record; returns its values in the file frame."""
    r = Record(path, index, raw)
    out = {"episode_id": r.id, "scene_id": r.get(raw, "scene_id", str)}
    out["start"] = r.vector(raw, "start_position", 3)
    out["rotation"] = r.unit_quaternion(raw, "start_rotation")
    goals = r.get(raw, "goals", list)
    if not goals or not isinstance(goals[0], dict):
        raise r.error("goals", f"expected a non-empty list of {{position}} objects, got {brief(goals)}")
    out["goal"] = r.vector(goals[0], "position", 3, "goals[0].")
    out["goal_radius"] = r.number(goals[0], "radius", "goals[0].", low=0.0, low_open=True, default=None,
                                  null_ok=True, unit=" m")
    if out["goal_radius"] is None:
        out["goal_radius"] = DEFAULT_GOAL_RADIUS
    info = r.get(raw, "info", dict, default={})
    out["geodesic_distance"] = r.number(info, "geodesic_distance", "info.", low=0.0, unit=" m")
    n = r.count(info, "human_num", "info.", default=0)
    out["waypoints"] = np.array(
        [[r.vector(info, f"human_{i}_waypoint_{w}_position", 3, "info.") for w in range(3)] for i in range(n)]
    ).reshape(n, 3, 3)
    out["human_rotations"] = [r.unit_quaternion(info, f"human_{i}_waypoint_0_rotation", "info.", None)
                              for i in range(n)]
    low, high = HUMAN_SPEED_LIMITS
    out["speeds"] = [r.number(info, f"human_{i}_speed", "info.", low=low, high=high, low_open=True, default=None,
                              unit=" m/s") for i in range(n)]
    out["record"] = r
    return out

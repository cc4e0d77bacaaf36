"""Episodes and their files: Habitat PointNav-v1 gzip JSON with the Social-HM3D fields (SPEC §10).

A file holds ``{"episodes": [...]}``; each episode::

    {"episode_id": "0", "scene_id": "home/home_00000.glb",
     "start_position": [x, y, z], "start_rotation": [qx, qy, qz, qw],
     "goals": [{"position": [x, y, z], "radius": 0.2}],
     "info": {"geodesic_distance": 7.3, "human_num": 2,
              "human_0_waypoint_0_position": [x, y, z], "human_0_waypoint_1_position": ...,
              "human_0_waypoint_2_position": ..., "human_0_waypoint_0_rotation": [qx, qy, qz, qw],
              "human_0_speed": 1.07, ...}}

Positions are in the scene file's own frame (y-up for Habitat ``.glb``) and go
through the scene's ``to_project`` transform. A rotation is a turn about the
file's up axis; the identity faces the file's front (Habitat's -z), which is
the project's +y, so ``yaw = pi/2 + angle``. ``scene_id`` is the scene file's
path relative to the scenes folder, as Habitat writes it. ``human_{i}_speed``
(m/s) is this project's addition; files without it (the authors') get speeds
drawn from the episode id and a seed: U(0.8, 1.2) x robot speed (SPEC §3).

As in Habitat, a split file whose ``episodes`` list is empty reads its episodes
from the per-scene files in the ``content/`` folder beside it.

The loader checks every episode (fields and types, scene file present, start,
goal and human waypoints on one navigable island) and raises one
:class:`~falcon.errors.FalconInputError` naming the file, the episode and the field.
"""

from __future__ import annotations

import gzip
import io
import json
import logging
import math
import zlib
from collections.abc import Mapping, MutableMapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from falcon.atomic import write_bytes
from falcon.errors import FalconInputError

log = logging.getLogger(__name__)

HUMAN_SPEED_RANGE = (0.8, 1.2)  # x robot speed, SPEC §3


@dataclass(eq=False)
class Episode:
    """One navigation episode in the project frame (z up, metres, yaw CCW from +x)."""

    episode_id: str
    scene_id: str  # scene file path relative to the scenes folder, e.g. "home/home_00000.glb"
    start: np.ndarray  # (2,) robot start x, y
    start_yaw: float  # rad
    goal: np.ndarray  # (2,) goal x, y
    geodesic_distance: float  # m, start to goal on the generator's grid
    human_waypoints: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 2)))  # (n, 3, 2) start, goal 1, goal 2
    human_start_yaw: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (n,) rad
    human_speeds: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (n,) m/s
    floor_z: float = 0.0  # m, project-frame height of the points (the floor)
    goal_radius: float = 0.2  # m, written as goals[0].radius

    @property
    def human_num(self) -> int:
        return len(self.human_waypoints)


# --- rotations ------------------------------------------------------------------------
def _file_up(to_project: np.ndarray) -> np.ndarray:
    """Unit vector of the file frame that ``to_project`` sends to project +z."""
    up = np.linalg.solve(np.asarray(to_project, dtype=np.float64)[:3, :3], [0.0, 0.0, 1.0])
    return up / np.linalg.norm(up)


def yaw_to_quaternion(yaw: float, to_project: np.ndarray) -> list[float]:
    """Project yaw (rad) -> ``[x, y, z, w]`` quaternion in the file frame (a turn about its up axis)."""
    half = 0.5 * (yaw - math.pi / 2)
    axis = _file_up(to_project) * math.sin(half)
    return [float(axis[0]) + 0.0, float(axis[1]) + 0.0, float(axis[2]) + 0.0, math.cos(half)]  # + 0.0: no "-0.0"


def quaternion_to_yaw(q, to_project: np.ndarray) -> float:
    """``[x, y, z, w]`` file-frame quaternion -> project yaw (rad, in [-pi, pi)); its twist about the up axis."""
    q = np.asarray(q, dtype=np.float64)
    angle = 2.0 * math.atan2(float(q[:3] @ _file_up(to_project)), float(q[3]))
    return (angle + math.pi / 2 + math.pi) % (2 * math.pi) - math.pi


def default_human_speeds(episode_id: str, n: int, seed: int = 0, robot_speed: float = 1.0) -> np.ndarray:
    """(n,) speeds (m/s) for a file without them: U(0.8, 1.2) x robot speed, from the episode id and ``seed``."""
    rng = np.random.default_rng([seed, zlib.crc32(str(episode_id).encode())])
    return rng.uniform(*HUMAN_SPEED_RANGE, size=n) * robot_speed


# --- writing --------------------------------------------------------------------------
def _point(scene, xy, z) -> list[float]:
    return [float(v) + 0.0 for v in scene.to_file_frame(np.array([xy[0], xy[1], z]))]


def episode_to_json(ep: Episode, scene) -> dict:
    """The Habitat PointNav-v1 record of ``ep``; ``scene`` supplies the file frame (``to_file_frame``, ``to_project``)."""
    info: dict = {"geodesic_distance": float(ep.geodesic_distance), "human_num": ep.human_num}
    for i in range(ep.human_num):
        for w in range(3):
            info[f"human_{i}_waypoint_{w}_position"] = _point(scene, ep.human_waypoints[i, w], ep.floor_z)
        info[f"human_{i}_waypoint_0_rotation"] = yaw_to_quaternion(float(ep.human_start_yaw[i]), scene.to_project)
        info[f"human_{i}_speed"] = float(ep.human_speeds[i])
    return {
        "episode_id": str(ep.episode_id),
        "scene_id": ep.scene_id,
        "start_position": _point(scene, ep.start, ep.floor_z),
        "start_rotation": yaw_to_quaternion(ep.start_yaw, scene.to_project),
        "goals": [{"position": _point(scene, ep.goal, ep.floor_z), "radius": float(ep.goal_radius)}],
        "info": info,
    }



def _gzip_json(obj) -> bytes:
    """Deterministic bytes: no timestamp or file name in the gzip header."""
    buf = io.BytesIO()
    with gzip.GzipFile(filename="", mode="wb", fileobj=buf, mtime=0) as f:
        f.write(json.dumps(obj, separators=(",", ":")).encode())
    return buf.getvalue()


def save_episodes(path, episodes: Sequence[Episode], scenes: Mapping[str, object], content: bool = False) -> Path:
    """Write ``episodes`` as one gzip JSON file (atomically); ``scenes`` maps each scene_id to its Scene.

    ``content=True`` writes Habitat's layout instead: ``path`` with an empty
    episode list plus ``content/<scene name>.json.gz`` per scene beside it.
    """
    path = Path(path)
    missing = sorted({e.scene_id for e in episodes} - set(scenes))
    if missing:
        raise ValueError(f"no Scene given for scene_id(s) {missing[:5]}")
    if not content:
        write_bytes(path, _gzip_json({"episodes": [episode_to_json(e, scenes[e.scene_id]) for e in episodes]}))
        return path
    by_scene: dict[str, list[dict]] = {}
    for e in episodes:
        by_scene.setdefault(e.scene_id, []).append(episode_to_json(e, scenes[e.scene_id]))
    names = {sid: Path(sid).name.split(".")[0] for sid in by_scene}
    if len(set(names.values())) != len(names):
        raise ValueError(f"scene ids share a file name, cannot write one content file each: {sorted(by_scene)}")
    for sid, records in by_scene.items():
        write_bytes(path.parent / "content" / f"{names[sid]}.json.gz", _gzip_json({"episodes": records}))
    write_bytes(path, _gzip_json({"episodes": []}))
    return path


# --- reading --------------------------------------------------------------------------
def _read_gzip_json(path: Path) -> list:
    try:
        with gzip.open(path, "rt", encoding="utf-8") as f:
            data = json.load(f)
    except FileNotFoundError as err:
        raise FalconInputError("episode file not found", path=path) from err
    except (OSError, EOFError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise FalconInputError(f"not a gzip JSON episode file ({type(err).__name__}: {err})", path=path) from err
    if not isinstance(data, dict) or not isinstance(data.get("episodes"), list):
        raise FalconInputError('expected a JSON object with an "episodes" list', path=path, field="episodes")
    return data["episodes"]


def read_episode_records(path) -> list[tuple[Path, int, dict]]:
    """``(file, index, record)`` for every episode of a split file, following ``content/`` when it is empty."""
    path = Path(path)
    records = _read_gzip_json(path)
    if records:
        return [(path, k, r) for k, r in enumerate(records)]
    content = path.parent / "content"
    files = sorted(content.glob("*.json.gz")) if content.is_dir() else []
    return [(f, k, r) for f in files for k, r in enumerate(_read_gzip_json(f))]


class _Record:
    """Typed access to one raw episode record; every failure names file, episode and field."""

    def __init__(self, path: Path, index: int, raw):
        self.path, self.index = path, index
        if not isinstance(raw, dict):
            raise FalconInputError(f"episode #{index}: expected a JSON object, got {type(raw).__name__}",
                                   path=path, field=f"episodes[{index}]")
        self.raw = raw
        self.id = "?"
        eid = self.get(raw, "episode_id", (str, int))
        self.id = str(eid)

    def error(self, name: str, message: str) -> FalconInputError:
        return FalconInputError(f"episode {self.id!r} (#{self.index}): {message}", path=self.path, field=name)

    def get(self, obj: dict, name: str, types, where: str = "", default=...):
        if name not in obj:
            if default is not ...:
                return default
            raise self.error(where + name, "missing")
        value = obj[name]
        if not isinstance(value, types) or isinstance(value, bool):
            accepted = " or ".join(t.__name__ for t in (types if isinstance(types, tuple) else (types,)))
            raise self.error(where + name, f"expected {accepted}, got {value!r}")
        return value

    def vector(self, obj: dict, name: str, n: int, where: str = "", default=...) -> np.ndarray:
        value = self.get(obj, name, list, where, default)
        if value is default:
            return value
        if len(value) != n or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value) \
                or not all(math.isfinite(v) for v in value):
            raise self.error(where + name, f"expected a list of {n} finite numbers, got {value!r}")
        return np.asarray(value, dtype=np.float64)


def _unit_quaternion(r: _Record, obj: dict, name: str, where: str, default=...):
    q = r.vector(obj, name, 4, where, default)
    if q is not None and abs(np.linalg.norm(q) - 1.0) > 1e-2:
        raise r.error(where + name, f"expected a unit quaternion [x, y, z, w], got {q.tolist()}")
    return q


def parse_record(path: Path, index: int, raw) -> dict:
    """Check the fields and types of one record; returns its values in the file frame."""
    r = _Record(path, index, raw)
    out = {"episode_id": r.id, "scene_id": r.get(raw, "scene_id", str)}
    out["start"] = r.vector(raw, "start_position", 3)
    out["rotation"] = _unit_quaternion(r, raw, "start_rotation", "")
    goals = r.get(raw, "goals", list)
    if not goals or not isinstance(goals[0], dict):
        raise r.error("goals", f"expected a non-empty list of {{position}} objects, got {goals!r}")
    out["goal"] = r.vector(goals[0], "position", 3, "goals[0].")
    radius = r.get(goals[0], "radius", (int, float, type(None)), "goals[0].", default=None)
    out["goal_radius"] = 0.2 if radius is None else float(radius)
    info = r.get(raw, "info", dict, default={})
    out["geodesic_distance"] = float(r.get(info, "geodesic_distance", (int, float), "info."))
    n = r.get(info, "human_num", int, "info.", default=0)
    if n < 0:
        raise r.error("info.human_num", f"expected an integer >= 0, got {n}")
    out["waypoints"] = np.array(
        [[r.vector(info, f"human_{i}_waypoint_{w}_position", 3, "info.") for w in range(3)] for i in range(n)]
    ).reshape(n, 3, 3)
    out["human_rotations"] = [_unit_quaternion(r, info, f"human_{i}_waypoint_0_rotation", "info.", None) for i in range(n)]
    speeds = [r.get(info, f"human_{i}_speed", (int, float), "info.", default=None) for i in range(n)]
    for i, s in enumerate(speeds):
        if s is not None and not (math.isfinite(s) and s > 0):
            raise r.error(f"info.human_{i}_speed", f"expected a speed > 0 m/s, got {s}")
    out["speeds"] = speeds
    out["record"] = r
    return out


def load_episodes(
    path,
    scenes_dir,
    *,
    scenes: MutableMapping[str, object] | None = None,
    navgrids: MutableMapping[str, object] | None = None,
    navgrid_cell: float = 0.05,
    robot_radius: float = 0.25,
    speed_seed: int = 0,
    robot_speed: float = 1.0,
) -> list[Episode]:
    """Read and validate an episode file; positions converted to the project frame.

    ``scenes_dir``: the folder ``scene_id`` paths are relative to. ``scenes`` /
    ``navgrids``: optional caches keyed by scene_id, filled with what the loader
    loads (``load_scene``; ``build_navgrid`` with ``navgrid_cell`` m cells and
    ``robot_radius`` m erosion) so the caller can reuse them. ``speed_seed`` and
    ``robot_speed`` (m/s) give the human speeds a file lacks.
    """
    from falcon.sim.navigation.navgrid import build_navgrid
    from falcon.sim.scenes.loading import load_scene

    path, scenes_dir = Path(path), Path(scenes_dir)
    scenes = {} if scenes is None else scenes
    navgrids = {} if navgrids is None else navgrids
    parsed = [parse_record(f, k, raw) for f, k, raw in read_episode_records(path)]
    seen: dict[str, Path] = {}
    episodes = []
    for p in parsed:
        r: _Record = p["record"]
        if p["episode_id"] in seen:
            raise r.error("episode_id", f"duplicate id, also in {seen[p['episode_id']]}")
        seen[p["episode_id"]] = r.path
        sid = p["scene_id"]
        if sid not in scenes:
            scene_path = scenes_dir / sid
            if not scene_path.is_file():
                raise r.error("scene_id", f"scene file {scene_path} not found (scene_id is relative to the scenes "
                                          f"folder {scenes_dir})")
            scenes[sid] = load_scene(scene_path)
        if sid not in navgrids:
            navgrids[sid] = build_navgrid(scenes[sid], cell=navgrid_cell, robot_radius=robot_radius)
        episodes.append(_to_episode(p, scenes[sid], navgrids[sid], speed_seed, robot_speed))
    log.info("%s: %d episodes on %d scenes", path, len(episodes), len({e.scene_id for e in episodes}))
    return episodes


def _to_episode(p: dict, scene, grid, speed_seed: int, robot_speed: float) -> Episode:
    """Convert one parsed record to the project frame and check it lies on one navigable island."""
    r: _Record = p["record"]
    start3 = scene.from_file_frame(p["start"])
    goal = scene.from_file_frame(p["goal"])[:2]
    way = scene.from_file_frame(p["waypoints"])[..., :2] if len(p["waypoints"]) else np.zeros((0, 3, 2))
    island = int(grid.island_of(start3[:2]))
    if island == 0:
        raise r.error("start_position", f"{p['start'].tolist()} is not on a navigable cell of {p['scene_id']}")
    if int(grid.island_of(goal)) != island:
        raise r.error("goals[0].position", f"{p['goal'].tolist()} is not on the start's navigable island")
    if len(way):
        off = np.argwhere(grid.island_of(way) != island)
        if len(off):
            i, w = off[0]
            raise r.error(f"info.human_{i}_waypoint_{w}_position",
                          f"{p['waypoints'][i, w].tolist()} is not on the robot's navigable island")
    n = len(way)
    drawn = default_human_speeds(p["episode_id"], n, speed_seed, robot_speed)
    speeds = np.array([drawn[i] if s is None else s for i, s in enumerate(p["speeds"])], dtype=np.float64)
    yaws = np.array([
        quaternion_to_yaw(q, scene.to_project) if q is not None
        else math.atan2(way[i, 1, 1] - way[i, 0, 1], way[i, 1, 0] - way[i, 0, 0])  # facing goal 1
        for i, q in enumerate(p["human_rotations"])
    ], dtype=np.float64)
    return Episode(
        episode_id=p["episode_id"],
        scene_id=p["scene_id"],
        start=start3[:2],
        start_yaw=quaternion_to_yaw(p["rotation"], scene.to_project),
        goal=goal,
        geodesic_distance=p["geodesic_distance"],
        human_waypoints=way,
        human_start_yaw=yaws,
        human_speeds=speeds,
        floor_z=float(start3[2]),
        goal_radius=p["goal_radius"],
    )

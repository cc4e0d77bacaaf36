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
``human_{i}_attention`` (optional, in [0, 1)) decides who ignores the robot
under ``env.humans_see_robot=orca``: human i is distracted when it is below
``env.distracted_fraction``. The built-in datasets record it (the sampler
writes :func:`default_human_attention`); a human without it (files from before,
the authors') gets that same value: the i-th draw of U[0, 1) seeded by
``ATTENTION_SEED`` and the episode id, so a cached file behaves as a rebuilt one.

As in Habitat, a split file whose ``episodes`` list is empty reads its episodes
from the per-scene files in the ``content/`` folder beside it.

The loader checks every episode and raises one
:class:`~falcon.errors.FalconInputError` naming the file, the episode, the
field, the value and what is accepted: fields, types and ranges
(:mod:`falcon.sim.episodes.records`: finite positions, unit quaternions,
geodesic distance >= 0, goal radius > 0, human speeds in
``records.HUMAN_SPEED_LIMITS``, counts >= 0, bounded file size), human
attention in [0, 1), ``scene_id`` inside the scenes folder
(:mod:`falcon.sim.episodes.scene_ids`), the scene file present, and start,
goal and human waypoints within :data:`FLOOR_TOLERANCE` of the scene's floor
and on one navigable island.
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
from falcon.sim.episodes.records import (
    DEFAULT_GOAL_RADIUS,
    Record,
    brief,
    is_finite,
    parse_record,
    read_episode_records,
)
from falcon.sim.episodes.scene_ids import scene_path

log = logging.getLogger(__name__)

HUMAN_SPEED_RANGE = (0.8, 1.2)  # x robot speed, SPEC §3
# A start, goal or human waypoint may lie this far (m) above or below the scene's
# floor: Habitat's navmesh sits within ~0.2 m of the floor mesh, and the grid has one floor.
FLOOR_TOLERANCE = 0.5
ATTENTION_SEED = 0xA77E  # with the episode id, seeds the attention of humans a file does not record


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
    goal_radius: float = DEFAULT_GOAL_RADIUS  # m, written as goals[0].radius
    human_attention: np.ndarray | None = None  # (n,) in [0, 1) as the file records it; None: derived (human_attention)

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


def default_human_attention(episode_id: str, n: int) -> np.ndarray:
    """(n,) attention in [0, 1) for a file without it: human i's is the i-th draw seeded by the episode id."""
    rng = np.random.default_rng([ATTENTION_SEED, zlib.crc32(str(episode_id).encode())])
    return rng.random(n)


def human_attention(ep: Episode) -> np.ndarray:
    """(n,) the episode's human attention: recorded in its file, else :func:`default_human_attention`."""
    if ep.human_attention is not None:
        return np.asarray(ep.human_attention, dtype=np.float64)
    return default_human_attention(ep.episode_id, ep.human_num)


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
        if ep.human_attention is not None:  # only where recorded (files from before and the authors' have none)
            info[f"human_{i}_attention"] = float(ep.human_attention[i])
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


# --- reading (the raw records: falcon.sim.episodes.records) ----------------------------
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

    ``scenes_dir``: the folder ``scene_id`` paths are relative to (a scene_id
    that leads outside it is refused before anything is opened). ``scenes`` /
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
    for p in parsed:
        p["attention"] = _attention(p)
    seen: dict[str, Path] = {}
    for p in parsed:  # every id and scene path checked before the first scene is opened
        r: Record = p["record"]
        if p["episode_id"] in seen:
            raise r.error("episode_id", f"duplicate id, also in {seen[p['episode_id']]}")
        seen[p["episode_id"]] = r.path
        p["scene_path"] = scene_path(scenes_dir, p["scene_id"], source=r.path, where=f"{r.label}: ")
    episodes = []
    for p in parsed:
        r, sid = p["record"], p["scene_id"]
        if sid not in scenes:
            if not p["scene_path"].is_file():
                raise r.error("scene_id", f"scene file {str(p['scene_path'])!r} not found (scene_id is relative to "
                                          f"the scenes folder {str(scenes_dir)!r})")
            scenes[sid] = load_scene(p["scene_path"])
        if sid not in navgrids:
            navgrids[sid] = build_navgrid(scenes[sid], cell=navgrid_cell, robot_radius=robot_radius)
        episodes.append(_to_episode(p, scenes[sid], navgrids[sid], speed_seed, robot_speed))
    log.info("%s: %d episodes on %d scenes", path, len(episodes), len({e.scene_id for e in episodes}))
    return episodes


def _attention(p: dict) -> np.ndarray | None:
    """(n,) the humans' ``info.human_{i}_attention``, derived for a human without it; None when no human has it."""
    r: Record = p["record"]
    info = r.raw.get("info", {})
    n = len(p["waypoints"])
    names = [f"human_{i}_attention" for i in range(n)]
    if not any(name in info for name in names):
        return None
    values = default_human_attention(p["episode_id"], n)
    for i, name in enumerate(names):
        if name in info:
            value = info[name]
            if not (is_finite(value) and 0.0 <= value < 1.0):
                raise r.error(f"info.{name}", f"got {brief(value)}; accepted: a number in [0, 1) (the human ignores "
                                              "the robot when it is below env.distracted_fraction)")
            values[i] = float(value)
    return values


def _check_points(p: dict, scene, grid) -> np.ndarray:
    """``(K, 3)`` project-frame start, goal and human waypoints, each checked to lie on the floor, on one island."""
    r: Record = p["record"]
    n = len(p["waypoints"])
    names = ["start_position", "goals[0].position"] + [
        f"info.human_{i}_waypoint_{w}_position" for i in range(n) for w in range(3)]
    file_points = np.concatenate([p["start"][None], p["goal"][None], p["waypoints"].reshape(-1, 3)])
    with np.errstate(over="ignore", invalid="ignore"):
        points = scene.from_file_frame(file_points)
    bad = np.flatnonzero(~np.all(np.isfinite(points), axis=-1))
    if len(bad):
        k = bad[0]
        raise r.error(names[k], f"{file_points[k].tolist()} is not finite in the project frame of {p['scene_id']}")
    dz = points[:, 2] - grid.floor_z
    bad = np.flatnonzero(np.abs(dz) > FLOOR_TOLERANCE)
    if len(bad):
        k = bad[0]
        raise r.error(names[k], f"{file_points[k].tolist()} is {dz[k]:+.2f} m from the floor of {p['scene_id']} "
                                f"(z = {grid.floor_z:.2f} m, project frame); accepted: within {FLOOR_TOLERANCE} m "
                                "of the floor (one floor per scene)")
    with np.errstate(over="ignore", invalid="ignore"):  # a point far off the grid: its cell index overflows
        islands = grid.island_of(points[:, :2])
    if islands[0] == 0:
        raise r.error(names[0], f"{file_points[0].tolist()} is not on a navigable cell of {p['scene_id']}")
    if islands[1] != islands[0]:
        raise r.error(names[1], f"{file_points[1].tolist()} is not on the start's navigable island")
    bad = np.flatnonzero(islands[2:] != islands[0]) + 2
    if len(bad):
        k = bad[0]
        raise r.error(names[k], f"{file_points[k].tolist()} is not on the robot's navigable island")
    return points


def _to_episode(p: dict, scene, grid, speed_seed: int, robot_speed: float) -> Episode:
    """Convert one parsed record to the project frame and check it lies on the floor, on one navigable island."""
    points = _check_points(p, scene, grid)
    start3, goal = points[0], points[1, :2]
    way = points[2:, :2].reshape(-1, 3, 2)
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
        human_attention=p["attention"],
    )

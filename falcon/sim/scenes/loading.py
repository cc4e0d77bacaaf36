"""Scene meshes in the project frame (z up, metres).

:func:`load_scene` reads ``.glb``/``.gltf``/``.obj``/``.ply`` with trimesh,
flattens a glTF node graph into one mesh with the node transforms applied, and
converts the file's up axis, front axis and scale into the project frame. The
up axis comes from, in order: the ``up`` argument, a Habitat
``NAME.stage_config.json`` beside the mesh (fields ``up``, ``front``,
``scale``), else it is detected (``y`` or ``z``, whichever gives the larger
horizontal floor slab: glTF says y-up, but many exports, such as Habitat's
``simple_room.glb``, are z-up in their raw coordinates). A ``.npy`` top-down
navigability map is extruded by :func:`falcon.sim.scenes.topdown.scene_from_topdown`.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import trimesh

from falcon.errors import FalconInputError
from falcon.sim.scenes.scene import UP_AXES, Scene, frame_transform
from falcon.sim.scenes.topdown import load_topdown

log = logging.getLogger(__name__)

MESH_SUFFIXES = (".glb", ".gltf", ".obj", ".ply")


def stage_config_path(path: Path) -> Path:
    """Habitat's ``NAME.stage_config.json`` beside ``NAME.glb``."""
    return path.with_name(path.name[: -len(path.suffix)] + ".stage_config.json")


def read_stage_config(path: Path) -> dict:
    """``{"up", "front", "scale"}`` from a Habitat stage config (missing fields absent)."""
    try:
        cfg = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise FalconInputError(f"cannot read the stage config: {err}", path=path) from err
    if not isinstance(cfg, dict):
        raise FalconInputError("a stage config must be a JSON object", path=path)
    out = {}
    for key in ("up", "front"):
        if key in cfg:
            v = cfg[key]
            if not (isinstance(v, list) and len(v) == 3 and all(isinstance(c, (int, float)) for c in v)):
                raise FalconInputError(f"expected a list of 3 numbers, got {v!r}", path=path, field=key)
            out[key] = v
    scale = cfg.get("scale", 1.0)
    units = cfg.get("units_to_meters", 1.0)
    try:
        out["scale"] = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,)) * float(units)
    except (TypeError, ValueError) as err:
        raise FalconInputError(f"expected a number or a list of 3 numbers, got {scale!r}", path=path, field="scale") from err
    return out


def detect_up_axis(mesh: trimesh.Trimesh, bin_height: float = 0.1) -> str:
    """``"y"`` or ``"z"``: the file axis whose largest horizontal slab facing it is larger."""
    best, best_area = "z", -1.0
    for axis, k in (("z", 2), ("y", 1)):
        facing = mesh.face_normals[:, k] >= 0.966
        if not facing.any():
            continue
        h = mesh.triangles_center[facing, k]
        bins = np.floor((h - h.min()) / bin_height).astype(np.int64)
        area = np.bincount(bins, weights=mesh.area_faces[facing]).max()
        if area > best_area:
            best, best_area = axis, area
    return best


def load_mesh_file(path: Path) -> trimesh.Trimesh:
    """One flattened ``Trimesh`` in the file's own frame; trimesh errors become FalconInputError."""
    try:
        mesh = trimesh.load(str(path), force="mesh")
    except Exception as err:  # trimesh raises many types for corrupt files
        raise FalconInputError(f"cannot read the mesh ({type(err).__name__}: {err})", path=path) from err
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise FalconInputError("the mesh is empty (no triangles)", path=path)
    if not np.all(np.isfinite(mesh.vertices)):
        raise FalconInputError("the mesh has non-finite vertex coordinates", path=path)
    if mesh.faces.min() < 0 or mesh.faces.max() >= len(mesh.vertices):  # trimesh loads them; the first use fails
        raise FalconInputError(f"the mesh has face indices outside its {len(mesh.vertices)} vertices (a corrupt file)",
                               path=path)
    return mesh


def _procedural_meta(path: Path) -> dict:
    """Metadata of a procedural scene (``NAME.json`` with ``family`` and ``seed``), else ``{}``."""
    meta_path = path.with_suffix(".json")
    if not meta_path.is_file():
        return {}
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return {}  # some other JSON beside the mesh: not ours to judge
    return meta if isinstance(meta, dict) and {"family", "seed"} <= meta.keys() else {}


def load_scene(path, up: str | None = None, scale: float | None = None) -> Scene:
    """Load a scene file into the project frame (z up, metres).

    ``up``: ``"y"`` or ``"z"`` (file up axis; ``None``: stage config, else
    detected). ``scale``: file units -> metres (``None``: stage config, else 1).
    Raises :class:`FalconInputError` for a missing, unreadable or empty file.
    """
    path = Path(path)
    if up is not None and up not in UP_AXES:
        raise FalconInputError(f"unknown up axis {up!r}; accepted: {', '.join(UP_AXES)}", path=path, field="up")
    if scale is not None and not (np.isfinite(scale) and scale > 0):
        raise FalconInputError(f"scale must be a positive number, got {scale}", path=path, field="scale")
    if not path.is_file():
        raise FalconInputError("file not found", path=path)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        return load_topdown(path)
    if suffix not in MESH_SUFFIXES:
        raise FalconInputError(f"unsupported file type {suffix!r}; accepted: {', '.join(MESH_SUFFIXES + ('.npy',))}", path=path)
    mesh = load_mesh_file(path)
    cfg_path = stage_config_path(path)
    cfg = read_stage_config(cfg_path) if cfg_path.is_file() else {}
    up_source = "argument" if up is not None else ("stage_config" if "up" in cfg else "detected")
    up_value = up if up is not None else cfg.get("up") or detect_up_axis(mesh)
    front = cfg.get("front") if up is None else None
    scale_value = scale if scale is not None else cfg.get("scale", 1.0)
    try:
        to_project = frame_transform(up_value, front, scale_value)
    except ValueError as err:
        raise FalconInputError(str(err), path=cfg_path if cfg else path) from err
    mesh.apply_transform(to_project)
    log.debug("loaded %s: %d triangles, up %s (%s)", path, len(mesh.faces), up_value, up_source)
    meta = {"up": up_value, "up_source": up_source, "scale": np.broadcast_to(scale_value, (3,)).tolist()}
    meta.update(_procedural_meta(path))
    return Scene(mesh=mesh, name=path.stem, source=path, to_project=to_project, meta=meta)

"""A scene: one triangle mesh in the project frame (z up, metres), and the frame transform.

:func:`frame_transform` takes a file frame (its up axis, front axis and scale)
to the project frame; :mod:`falcon.sim.scenes.loading` reads scene files with it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

UP_AXES = ("y", "z")
_AXIS = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
# Habitat's default front for a y-up asset is -z; it maps to the project's +y.
_DEFAULT_FRONT = {"y": (0.0, 0.0, -1.0), "z": (0.0, 1.0, 0.0)}


@dataclass
class Scene:
    """One scene: a single triangle mesh in the project frame plus where it came from."""

    mesh: trimesh.Trimesh  # project frame (z-up, metres), one flattened mesh
    name: str  # file stem or generated name
    source: Path | None  # file it was loaded from (None for generated scenes)
    to_project: np.ndarray  # (4, 4) file frame -> project frame (incl. scale)
    meta: dict = field(default_factory=dict)  # e.g. family, seed, area for procedural scenes

    def to_file_frame(self, xyz) -> np.ndarray:
        """``(..., 3)`` project-frame points -> the scene file's own frame."""
        xyz = np.asarray(xyz, dtype=np.float64)
        inv = np.linalg.inv(self.to_project)
        return xyz @ inv[:3, :3].T + inv[:3, 3]

    def from_file_frame(self, xyz) -> np.ndarray:
        """``(..., 3)`` points in the scene file's frame -> project frame."""
        xyz = np.asarray(xyz, dtype=np.float64)
        return xyz @ self.to_project[:3, :3].T + self.to_project[:3, 3]


def frame_transform(up, front=None, scale=1.0) -> np.ndarray:
    """``(4, 4)`` rotation+scale taking a file frame with ``up``/``front`` to the project frame.

    ``up``: ``"y"``, ``"z"`` or a 3-vector; ``front``: 3-vector (default: Habitat's
    ``-z`` for y-up, ``+y`` for z-up); ``scale``: scalar or 3-vector, applied
    in the file frame. The file's up maps to +z and its front to +y.
    """
    if isinstance(up, str):
        if up not in UP_AXES:
            raise ValueError(f"up must be one of {UP_AXES} or a 3-vector, got {up!r}")
        front = _DEFAULT_FRONT[up] if front is None else front
        up = _AXIS[up]
    up = _unit(up, "up")
    if front is None:
        # Habitat's default (-z) for a y-like up, else +y; made perpendicular to up.
        ref = np.array(_DEFAULT_FRONT["y"] if abs(up[1]) > 0.7 else _DEFAULT_FRONT["z"])
        front = ref - np.dot(ref, up) * up
    front = _unit(front, "front")
    if abs(np.dot(up, front)) > 1e-6:
        raise ValueError(f"front {front.tolist()} is not perpendicular to up {up.tolist()}")
    right = np.cross(front, up)
    rot = np.stack([right, front, up])  # rows: project x, y, z in file coordinates
    scale = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,))
    if np.any(scale <= 0):
        raise ValueError(f"scale must be > 0, got {scale.tolist()}")
    out = np.eye(4)
    out[:3, :3] = rot @ np.diag(scale)
    return out


def _unit(v, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) == 0:
        raise ValueError(f"{name} must be a non-zero 3-vector, got {v.tolist()}")
    return v / np.linalg.norm(v)

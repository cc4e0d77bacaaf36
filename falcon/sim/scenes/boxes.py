"""Meshes of axis-aligned boxes: the building block of procedural and top-down scenes."""

from __future__ import annotations

import numpy as np
import trimesh

_BOX = trimesh.creation.box()  # unit cube at the origin, outward winding


def boxes_mesh(lo: np.ndarray, hi: np.ndarray) -> trimesh.Trimesh:
    """One mesh of ``N`` closed axis-aligned boxes ``[lo_i, hi_i]`` (12 triangles each)."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    unit = _BOX.vertices + 0.5  # [0, 1]^3
    verts = lo[:, None, :] + unit[None] * (hi - lo)[:, None, :]
    faces = _BOX.faces[None] + 8 * np.arange(len(lo))[:, None, None]
    return trimesh.Trimesh(verts.reshape(-1, 3), faces.reshape(-1, 3), process=False)

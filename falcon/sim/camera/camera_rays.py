"""Pinhole camera rays for the depth renderer: per-pixel coefficients and a ray-filling kernel.

A level pinhole camera (no pitch, no roll) looking along the robot's yaw. For
pixel ``(row, col)`` of a square ``n x n`` image (row 0 = top) the ray through
the pixel centre has, in the camera frame (forward, left, up),

    direction = (1, lateral[col], up[row])
    lateral[col] = -(col + 0.5 - n/2) / f,   up[row] = -(row + 0.5 - n/2) / f,
    f = (n/2) / tan(hfov/2)                  (focal length, pixels)

The forward component is exactly 1, so the ray parameter ``t`` of a hit *is*
its z-depth along the optical axis (Habitat's depth convention), with no
per-pixel conversion, and the same unnormalised directions go to embree
(which reports ``t`` in units of the direction's length).

Horizontal ray directions depend on the column only and vertical slopes on the
row only; :mod:`falcon.sim.camera.cylinders` uses this to intersect upright cylinders
per column instead of per pixel.
"""

from __future__ import annotations

import math

import numba
import numpy as np


def pixel_coefficients(resolution: int, hfov_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame ray slopes ``(lateral (n,), up (n,))`` per column and per row, float64.

    ``lateral[col]`` is the leftward component and ``up[row]`` the upward
    component of the ray through the pixel centre, both per unit of forward
    distance. The image is square with square pixels, so the vertical FoV equals
    the horizontal one.
    """
    focal = (resolution / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    centred = (np.arange(resolution, dtype=np.float64) + 0.5 - resolution / 2.0) / focal
    return -centred, -centred.copy()


@numba.njit(cache=True, nogil=True)
def fill_rays(
    origins: np.ndarray,  # (B * n * n, 3) float32, written
    directions: np.ndarray,  # (B * n * n, 3) float32, written
    tfar: np.ndarray,  # (B * n * n,) float32, written: max_depth (embree's far clip)
    row0: int,  # first flattened image row (b * n + row) to fill
    row1: int,  # one past the last
    lateral: np.ndarray,  # (n,) float64, see pixel_coefficients
    up: np.ndarray,  # (n,) float64
    cam: np.ndarray,  # (B, 3) float64 world camera position x, y, z
    cos_yaw: np.ndarray,  # (B,) float64
    sin_yaw: np.ndarray,  # (B,) float64
    max_depth: float,  # metres
) -> None:
    """Write the world-frame rays of image rows ``row0 .. row1`` of the flattened ``(B, row)`` batch.

    Runs without the GIL so that the renderer's worker threads fill their own
    chunk of the batch in parallel.
    """
    n = lateral.shape[0]
    lat32 = lateral.astype(np.float32)
    far = np.float32(max_depth)
    for g in range(row0, row1):
        b = g // n
        c_yaw = np.float32(cos_yaw[b])
        s_yaw = np.float32(sin_yaw[b])
        ox = np.float32(cam[b, 0])
        oy = np.float32(cam[b, 1])
        oz = np.float32(cam[b, 2])
        dz = np.float32(up[g - b * n])
        base = g * n
        for c in range(n):
            i = base + c
            directions[i, 0] = c_yaw - s_yaw * lat32[c]
            directions[i, 1] = s_yaw + c_yaw * lat32[c]
            directions[i, 2] = dz
            origins[i, 0] = ox
            origins[i, 1] = oy
            origins[i, 2] = oz
            tfar[i] = far


def ray_chunks(scene_index: np.ndarray, n_threads: int, units_per_env: int, rays_per_unit: int,
               cache: dict) -> list[tuple[int, int, list[tuple[int, int, int]]]]:
    """Split a batch's rays into one chunk per thread, each with its embree calls (the camera's and the lidar's).

    Rays are flat: unit ``u`` (an image row, or a whole scan) holds rays
    ``[u·r, (u+1)·r)`` and sub-environment ``b`` holds units ``[b·k, (b+1)·k)``.
    A chunk is ``(unit0, unit1, [(scene, ray0, ray1), ...])``; an embree call
    covers consecutive rays of one scene. ``cache`` keeps the plan of each
    scene assignment (they change only at episode resets).
    """
    key = scene_index.tobytes()
    plan = cache.get(key)
    if plan is not None:
        return plan
    k, r = units_per_env, rays_per_unit
    total = len(scene_index) * k
    n_chunks = max(1, min(n_threads, total))
    cuts = np.linspace(0, total, n_chunks + 1).round().astype(np.int64)
    scene_cuts = (np.flatnonzero(np.diff(scene_index)) + 1) * k * r  # rays where the scene changes
    chunks = []
    for u0, u1 in zip(cuts[:-1].tolist(), cuts[1:].tolist()):
        ray0, ray1 = u0 * r, u1 * r
        edges = [ray0, *scene_cuts[(scene_cuts > ray0) & (scene_cuts < ray1)].tolist(), ray1]
        chunks.append((u0, u1, [(int(scene_index[a // (k * r)]), a, b) for a, b in zip(edges[:-1], edges[1:])]))
    if len(cache) >= 1024:  # keep the cache small
        cache.clear()
    cache[key] = chunks
    return chunks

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
row only; :mod:`falcon.envs.cylinders` uses this to intersect upright cylinders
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
    ray0: int,  # first flattened ray index to fill
    ray1: int,  # one past the last
    lateral: np.ndarray,  # (n,) float64, see pixel_coefficients
    up: np.ndarray,  # (n,) float64
    cam: np.ndarray,  # (B, 3) float64 world camera position x, y, z
    cos_yaw: np.ndarray,  # (B,) float64
    sin_yaw: np.ndarray,  # (B,) float64
    max_depth: float,  # metres
) -> None:
    """Write world-frame rays ``ray0 .. ray1`` of the flattened ``(B, row, col)`` batch.

    Runs without the GIL so that the renderer's worker threads fill their own
    chunk of the batch in parallel.
    """
    n = lateral.shape[0]
    per_image = n * n
    for i in range(ray0, ray1):
        b = i // per_image
        p = i - b * per_image
        row = p // n
        lat = lateral[p - row * n]
        directions[i, 0] = cos_yaw[b] - sin_yaw[b] * lat
        directions[i, 1] = sin_yaw[b] + cos_yaw[b] * lat
        directions[i, 2] = up[row]
        origins[i, 0] = cam[b, 0]
        origins[i, 1] = cam[b, 1]
        origins[i, 2] = cam[b, 2]
        tfar[i] = max_depth

"""Exact ray casting of upright cylinders (the humans) and compositing onto a depth image.

Humans are closed upright cylinders (side wall, top cap, bottom cap) standing on
the floor. The camera is level, so a ray's horizontal direction depends on the
image column only (see :mod:`falcon.sim.camera.camera_rays`): the ray meets a
cylinder's infinite vertical tube over an interval ``[t_in, t_out]`` that is
solved once per (sub-environment, human, column), and meets the cylinder's
height slab ``[floor_z, floor_z + height]`` over an interval that depends on the
row only. The ray is inside the solid for the overlap of the two intervals; its
first surface hit at ``t > 0`` is the overlap's start, or the overlap's end when
the camera is inside the cylinder (what a closed mesh gives a ray caster that
does not cull back faces, like embree). ``t`` is the z-depth (forward
component of the ray direction is 1), so it compares directly with the static
scene's depth.

Cost: one quadratic per (env, human, column) and a few comparisons per covered
pixel, so compositing six humans costs a small fraction of the ray casting.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def cylinder_columns(
    cam: np.ndarray,  # (B, 3) float64 world camera position
    cos_yaw: np.ndarray,  # (B,) float64
    sin_yaw: np.ndarray,  # (B,) float64
    lateral: np.ndarray,  # (n,) float64 leftward ray slope per column
    centres: np.ndarray,  # (B, M, 2) float64 world xy of each cylinder's axis
    mask: np.ndarray,  # (B, M) bool, True where the human exists
    radius: float,  # metres
    t_in: np.ndarray,  # (B, M, n) float64, written: tube entry depth (inf: column misses)
    t_out: np.ndarray,  # (B, M, n) float64, written: tube exit depth (-inf: column misses)
    col_lo: np.ndarray,  # (B, M) int64, written: first column that can see the cylinder
    col_hi: np.ndarray,  # (B, M) int64, written: one past the last such column
) -> None:
    """Solve the horizontal ray / circle intersection per (env, human, column).

    With the ray's horizontal position ``w + t * d`` (``w`` the camera minus the
    axis, ``d`` the column's horizontal direction), ``|w + t d|^2 = r^2`` gives
    ``t = (-w.d -+ sqrt((w.d)^2 - |d|^2 (|w|^2 - r^2))) / |d|^2``. Columns whose
    tube interval lies wholly behind the camera are left out of ``[col_lo, col_hi)``.
    """
    n_env, n_human = mask.shape
    n = lateral.shape[0]
    r2 = radius * radius
    for b in range(n_env):
        for m in range(n_human):
            lo = n
            hi = 0
            if mask[b, m]:
                wx = cam[b, 0] - centres[b, m, 0]
                wy = cam[b, 1] - centres[b, m, 1]
                cc = wx * wx + wy * wy - r2
                for c in range(n):
                    dx = cos_yaw[b] - sin_yaw[b] * lateral[c]
                    dy = sin_yaw[b] + cos_yaw[b] * lateral[c]
                    a = dx * dx + dy * dy  # >= 1: the forward component is 1
                    half_b = wx * dx + wy * dy
                    disc = half_b * half_b - a * cc
                    if disc >= 0.0:
                        sq = math.sqrt(disc)
                        t1 = (-half_b - sq) / a
                        t2 = (-half_b + sq) / a
                        if t2 > 0.0:
                            t_in[b, m, c] = t1
                            t_out[b, m, c] = t2
                            if c < lo:
                                lo = c
                            hi = c + 1
                            continue
                    t_in[b, m, c] = math.inf
                    t_out[b, m, c] = -math.inf
            if hi <= lo:
                lo = 0
                hi = 0
            col_lo[b, m] = lo
            col_hi[b, m] = hi


@numba.njit(cache=True, nogil=True)
def composite_rows(
    out: np.ndarray,  # (B * n, n) float32, written: normalised depth rows
    tfar: np.ndarray,  # (B * n * n,) float32 static-scene z-depth per ray (max_depth on a miss)
    row0: int,  # first flattened image row (b * n + row) to write
    row1: int,  # one past the last
    up: np.ndarray,  # (n,) float64 upward ray slope per row
    cam: np.ndarray,  # (B, 3) float64 world camera position
    floor_z: np.ndarray,  # (B,) float64 floor height under each robot
    height: float,  # cylinder height above the floor, metres
    t_in: np.ndarray,  # (B, M, n) from cylinder_columns
    t_out: np.ndarray,  # (B, M, n)
    col_lo: np.ndarray,  # (B, M)
    col_hi: np.ndarray,  # (B, M)
    max_depth: float,  # metres; output = min(scene, humans) / max_depth
) -> None:
    """Write rows ``row0 .. row1`` of the image batch: scene depth, then the nearer cylinders.

    Runs without the GIL, so worker threads composite their own rows.
    """
    n = up.shape[0]
    n_human = col_lo.shape[1]
    for g in range(row0, row1):
        b = g // n
        row = g - b * n
        base = g * n
        for c in range(n):
            out[g, c] = min(tfar[base + c] / max_depth, 1.0)
        # The row's ray is inside the height slab for t in [s0, s1].
        slope = up[row]
        oz = cam[b, 2]
        z_lo = floor_z[b]
        z_hi = z_lo + height
        if slope > 0.0:
            s0 = (z_lo - oz) / slope
            s1 = (z_hi - oz) / slope
        elif slope < 0.0:
            s0 = (z_hi - oz) / slope
            s1 = (z_lo - oz) / slope
        elif z_lo <= oz <= z_hi:
            s0 = -math.inf
            s1 = math.inf
        else:
            continue
        for m in range(n_human):
            for c in range(col_lo[b, m], col_hi[b, m]):
                enter = max(t_in[b, m, c], s0)
                leave = min(t_out[b, m, c], s1)
                if enter > leave:
                    continue
                t = enter if enter > 0.0 else leave
                if t <= 0.0:
                    continue
                depth = t / max_depth
                if depth < out[g, c]:
                    out[g, c] = depth

"""The linear programs of ORCA (RVO2's ``linearProgram1/2/3``), as numba kernels.

A half-plane ("ORCA line") is a row ``[px, py, dx, dy]`` of a ``(L, 4)`` float64
array: a point on the line and its unit direction; the permitted velocities lie
on the *left* of the direction (``det(d, p - v) <= 0``).

- :func:`linear_program1` optimises on one line, bounded by the lines before it
  and the max-speed disc.
- :func:`linear_program2` is the incremental 2D program (Seidel-style, in the
  order the lines are given) against the max-speed disc; it returns the index
  of the first line it could not satisfy (``n`` on success).
- :func:`linear_program3` is the fallback when the 2D program is infeasible: it
  minimises the largest violation of the agent lines while the first
  ``n_obst`` lines (the static obstacles) stay hard.

The control flow and tolerances follow van den Berg et al. (2011) and the RVO2
library so that results agree with it to float32 precision; arithmetic here is
float64.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

# RVO2's tolerance for (almost) parallel lines, in the units of det(unit, unit).
RVO_EPSILON = 1e-5


@nb.njit(cache=True, inline="always")
def det(ax, ay, bx, by):
    """2D cross product ``a x b``."""
    return ax * by - ay * bx


@nb.njit(cache=True)
def linear_program1(lines, line_no, radius, opt_x, opt_y, direction_opt):
    """Optimise on line ``line_no`` subject to lines ``0..line_no-1`` and the disc.

    Returns ``(ok, x, y)``; ``ok`` is False when the constraints leave nothing
    on this line (the caller then keeps its previous result).
    """
    px = lines[line_no, 0]
    py = lines[line_no, 1]
    dx = lines[line_no, 2]
    dy = lines[line_no, 3]
    dot = px * dx + py * dy
    disc = dot * dot + radius * radius - (px * px + py * py)
    if disc < 0.0:
        # The max-speed disc fully invalidates this line.
        return False, 0.0, 0.0
    sq = math.sqrt(disc)
    t_left = -dot - sq
    t_right = -dot + sq
    for i in range(line_no):
        denom = det(dx, dy, lines[i, 2], lines[i, 3])
        numer = det(lines[i, 2], lines[i, 3], px - lines[i, 0], py - lines[i, 1])
        if abs(denom) <= RVO_EPSILON:
            # Lines (almost) parallel: either line i excludes this one or is irrelevant.
            if numer < 0.0:
                return False, 0.0, 0.0
            continue
        t = numer / denom
        if denom >= 0.0:
            t_right = min(t_right, t)  # line i bounds this line on the right
        else:
            t_left = max(t_left, t)  # line i bounds this line on the left
        if t_left > t_right:
            return False, 0.0, 0.0
    if direction_opt:
        if opt_x * dx + opt_y * dy > 0.0:
            return True, px + t_right * dx, py + t_right * dy
        return True, px + t_left * dx, py + t_left * dy
    t = dx * (opt_x - px) + dy * (opt_y - py)
    if t < t_left:
        t = t_left
    elif t > t_right:
        t = t_right
    return True, px + t * dx, py + t * dy


@nb.njit(cache=True)
def linear_program2(lines, n_lines, radius, opt_x, opt_y, direction_opt, rx, ry):
    """Incremental 2D linear program over ``lines[:n_lines]`` and the disc.

    ``(rx, ry)`` is ignored on entry (kept for a uniform signature); returns
    ``(fail, x, y)`` where ``fail == n_lines`` means every line was satisfied,
    otherwise ``(x, y)`` is the best result before line ``fail``.
    """
    if direction_opt:
        # The optimisation vector is a unit direction here.
        rx = opt_x * radius
        ry = opt_y * radius
    elif opt_x * opt_x + opt_y * opt_y > radius * radius:
        norm = math.sqrt(opt_x * opt_x + opt_y * opt_y)
        rx = opt_x / norm * radius
        ry = opt_y / norm * radius
    else:
        rx = opt_x
        ry = opt_y
    for i in range(n_lines):
        if det(lines[i, 2], lines[i, 3], lines[i, 0] - rx, lines[i, 1] - ry) > 0.0:
            ok, nx, ny = linear_program1(lines, i, radius, opt_x, opt_y, direction_opt)
            if not ok:
                return i, rx, ry
            rx = nx
            ry = ny
    return n_lines, rx, ry


@nb.njit(cache=True)
def linear_program3(lines, n_lines, n_obst, begin_line, radius, rx, ry, proj):
    """3D fallback: minimise the worst violation of agent lines, obstacle lines hard.

    ``proj`` is scratch space of at least ``n_lines`` rows. Returns ``(x, y)``.
    """
    distance = 0.0
    for i in range(begin_line, n_lines):
        ix = lines[i, 0]
        iy = lines[i, 1]
        idx = lines[i, 2]
        idy = lines[i, 3]
        if det(idx, idy, ix - rx, iy - ry) > distance:
            # The result violates line i by more than the current worst.
            n_proj = n_obst
            for k in range(n_obst):
                proj[k, 0] = lines[k, 0]
                proj[k, 1] = lines[k, 1]
                proj[k, 2] = lines[k, 2]
                proj[k, 3] = lines[k, 3]
            for j in range(n_obst, i):
                jdx = lines[j, 2]
                jdy = lines[j, 3]
                determinant = det(idx, idy, jdx, jdy)
                if abs(determinant) <= RVO_EPSILON:
                    if idx * jdx + idy * jdy > 0.0:
                        continue  # parallel, same direction
                    # Parallel, opposite directions: the bisector is midway.
                    qx = 0.5 * (ix + lines[j, 0])
                    qy = 0.5 * (iy + lines[j, 1])
                else:
                    s = det(jdx, jdy, ix - lines[j, 0], iy - lines[j, 1]) / determinant
                    qx = ix + s * idx
                    qy = iy + s * idy
                ddx = jdx - idx
                ddy = jdy - idy
                norm = math.sqrt(ddx * ddx + ddy * ddy)
                proj[n_proj, 0] = qx
                proj[n_proj, 1] = qy
                proj[n_proj, 2] = ddx / norm
                proj[n_proj, 3] = ddy / norm
                n_proj += 1
            tmp_x = rx
            tmp_y = ry
            fail, nx, ny = linear_program2(proj, n_proj, radius, -idy, idx, True, rx, ry)
            if fail < n_proj:
                # In principle impossible (the result is feasible by construction);
                # a failure is float round-off, so RVO2 keeps the current result.
                rx = tmp_x
                ry = tmp_y
            else:
                rx = nx
                ry = ny
            distance = det(idx, idy, ix - rx, iy - ry)
    return rx, ry


def solve(lines: np.ndarray, n_obst: int, radius: float, opt: np.ndarray) -> np.ndarray:
    """Python entry point: the velocity ORCA picks for ``lines`` (the 2D program, then 3D if needed).

    ``lines`` (L, 4) with the ``n_obst`` obstacle lines first; ``opt`` (2,) the
    preferred velocity; ``radius`` the max speed. Used by tests.
    """
    lines = np.ascontiguousarray(lines, dtype=np.float64).reshape(-1, 4)
    n = lines.shape[0]
    fail, x, y = linear_program2(lines, n, float(radius), float(opt[0]), float(opt[1]), False, 0.0, 0.0)
    if fail < n:
        x, y = linear_program3(lines, n, int(n_obst), fail, float(radius), x, y, np.empty((n, 4)))
    return np.array([x, y])

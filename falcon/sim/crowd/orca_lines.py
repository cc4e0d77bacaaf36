"""ORCA half-planes ("ORCA lines") of one agent, as in RVO2's ``Agent::computeNewVelocity``.

- :func:`obstacle_lines`: RVO2's obstacle neighbour query (its k-d tree, with
  subtree bounding boxes to skip out-of-range subtrees) and the obstacle lines:
  collisions with a vertex or an edge, oblique views, convex / non-convex
  vertices, already-covered edges, legs and foreign legs (horizon ``tho``).
  One deviation from RVO2: an edge that leaves its line to a neighbour (its
  nearest boundary is a foreign leg) keeps that neighbour from being skipped
  as already covered (:func:`_delegate`); RVO2 skips both and lets agents into
  obstacles its k-d tree cut (tests/test_orca_obstacles.py).
- :func:`agent_lines`: the ``max_neighbors`` nearest active agents within
  ``neighbor_dist`` (:mod:`falcon.sim.crowd.orca_neighbors`) and their
  reciprocal lines (horizon ``th``; overlapping pairs use the cut-off circle of
  one time step ``dt``).

Lines are rows ``[px, py, dx, dy]`` of a scratch array, obstacle lines first.
"""

from __future__ import annotations

import math

import numba as nb

from falcon.sim.crowd.orca_lp import RVO_EPSILON, det
from falcon.sim.crowd.orca_neighbors import grid_neighbors, scan_neighbors


@nb.njit(cache=True, inline="always")
def box_dist_sq(box, node, px, py):
    """Squared distance from a point to a node's subtree bounding box."""
    dx = max(box[node, 0] - px, 0.0, px - box[node, 2])
    dy = max(box[node, 1] - py, 0.0, py - box[node, 3])
    return dx * dx + dy * dy


_OPEN, _COVERED, _DELEGATED, _REDO = 0.0, 1.0, 2.0, 3.0  # candidate states in obstacle_lines


@nb.njit(cache=True, inline="always")
def _delegate(vertex, n_nb, cand_d, cand_e):
    """An edge whose nearest boundary is a foreign leg leaves its line to the neighbouring edge from ``vertex``.

    RVO2 skips such an edge, trusting the neighbour's own line. But the neighbour may be (or have
    been) skipped as covered by a third edge's line, which covers the neighbour's velocity obstacle
    and not the deferring edge's: a box edge cut by RVO2's k-d tree at a crossing segment let an
    agent 1 cm into the box that way. The neighbour is therefore never skipped as covered: marked
    ``_DELEGATED`` if not yet reached, ``_REDO`` (returns True: a second pass) if already skipped.
    """
    for k in range(n_nb):
        if cand_e[k] == vertex:
            if cand_d[k] == _COVERED:
                cand_d[k] = _REDO
                return True
            if cand_d[k] == _OPEN:
                cand_d[k] = _DELEGATED
            return False
    return False


@nb.njit(cache=True, inline="always")
def obstacle_lines(px, py, vx, vy, r, max_speed, tho, set_id, obst, lines, cand_d, cand_e, stack):
    """Write the obstacle ORCA lines of one agent to ``lines``; returns their count.

    ``obst`` is :func:`falcon.sim.crowd.orca.pack_args` of an obstacle pack, ``set_id``
    the agent's set in it (-1 = none); the other arrays are scratch space.
    """
    P, U, NXT, PRV, CVX, node_vertex, node_left, node_right, node_box, node_edge, set_root, _ = obst
    if set_id < 0 or set_root[set_id] < 0:
        return 0
    rng = tho * max_speed + r
    range_sq = rng * rng
    # RVO2's queryObstacleTreeRecursive with an explicit stack: a node is first
    # expanded (descend to the agent's side), then revisited to try its own edge
    # and the far side. Subtrees whose bounding box is out of range are skipped:
    # they hold no neighbour, so the neighbours and their order are RVO2's.
    n_nb = 0
    root = set_root[set_id]
    if box_dist_sq(node_box, root, px, py) >= range_sq:
        return 0
    stack[0] = root
    top = 1
    while top > 0:
        top -= 1
        node = stack[top]
        revisit = node < 0
        if revisit:
            node = -node - 1
        ax = node_edge[node, 0]
        ay = node_edge[node, 1]
        bx = node_edge[node, 2]
        by = node_edge[node, 3]
        ex = bx - ax
        ey = by - ay
        left_of = det(ax - px, ay - py, ex, ey)
        if not revisit:
            stack[top] = -node - 1
            top += 1
            near = node_left[node] if left_of >= 0.0 else node_right[node]
            if near >= 0 and box_dist_sq(node_box, near, px, py) < range_sq:
                stack[top] = near
                top += 1
            continue
        len_sq = node_edge[node, 4]
        if left_of * left_of / len_sq >= range_sq:
            continue  # the splitting line, and all beyond it, is out of range
        if left_of < 0.0:
            # The agent is on the edge's right (outside): RVO2's insertObstacleNeighbor.
            s = ((px - ax) * ex + (py - ay) * ey) / len_sq
            if s < 0.0:
                d = (px - ax) ** 2 + (py - ay) ** 2
            elif s > 1.0:
                d = (px - bx) ** 2 + (py - by) ** 2
            else:
                d = (px - ax - s * ex) ** 2 + (py - ay - s * ey) ** 2
            if d < range_sq:
                k = n_nb
                while k > 0 and d < cand_d[k - 1]:
                    cand_d[k] = cand_d[k - 1]
                    cand_e[k] = cand_e[k - 1]
                    k -= 1
                cand_d[k] = d
                cand_e[k] = node_vertex[node]
                n_nb += 1
        far = node_right[node] if left_of >= 0.0 else node_left[node]
        if far >= 0 and box_dist_sq(node_box, far, px, py) < range_sq:
            stack[top] = far
            top += 1

    inv_t = 1.0 / tho
    r_sq = r * r
    n = 0
    # After the sort, cand_d holds each candidate's state (see _delegate). Two passes:
    # the second handles edges that were skipped as covered before another edge deferred to them.
    for q in range(n_nb):
        cand_d[q] = _OPEN
    redo = False
    for sweep in range(2):
        if sweep == 1 and not redo:
            break
        for q in range(n_nb):
            state = cand_d[q]
            if sweep == 1 and state != _REDO:
                continue
            o1 = cand_e[q]
            o2 = NXT[o1]
            r1x = P[o1, 0] - px
            r1y = P[o1, 1] - py
            r2x = P[o2, 0] - px
            r2y = P[o2, 1] - py
            covered = False
            for j in range(n if state == _OPEN else 0):
                if (det(inv_t * r1x - lines[j, 0], inv_t * r1y - lines[j, 1], lines[j, 2], lines[j, 3]) - inv_t * r
                        >= -RVO_EPSILON
                        and det(inv_t * r2x - lines[j, 0], inv_t * r2y - lines[j, 1], lines[j, 2], lines[j, 3])
                        - inv_t * r >= -RVO_EPSILON):
                    covered = True
                    break
            if covered:
                cand_d[q] = _COVERED
                continue
            dist_sq1 = r1x * r1x + r1y * r1y
            dist_sq2 = r2x * r2x + r2y * r2y
            ovx = P[o2, 0] - P[o1, 0]
            ovy = P[o2, 1] - P[o1, 1]
            s = (-r1x * ovx - r1y * ovy) / (ovx * ovx + ovy * ovy)
            dist_sq_line = (-r1x - s * ovx) ** 2 + (-r1y - s * ovy) ** 2
            if s < 0.0 and dist_sq1 <= r_sq:
                # Collision with the left vertex; ignored if non-convex.
                if CVX[o1]:
                    norm = math.sqrt(dist_sq1)
                    lines[n, 0] = 0.0
                    lines[n, 1] = 0.0
                    lines[n, 2] = -r1y / norm
                    lines[n, 3] = r1x / norm
                    n += 1
                continue
            if s > 1.0 and dist_sq2 <= r_sq:
                # Collision with the right vertex; ignored if non-convex or left to the next edge.
                if CVX[o2] and det(r2x, r2y, U[o2, 0], U[o2, 1]) >= 0.0:
                    norm = math.sqrt(dist_sq2)
                    lines[n, 0] = 0.0
                    lines[n, 1] = 0.0
                    lines[n, 2] = -r2y / norm
                    lines[n, 3] = r2x / norm
                    n += 1
                continue
            if 0.0 <= s <= 1.0 and dist_sq_line <= r_sq:
                # Collision with the edge itself.
                lines[n, 0] = 0.0
                lines[n, 1] = 0.0
                lines[n, 2] = -U[o1, 0]
                lines[n, 3] = -U[o1, 1]
                n += 1
                continue
            # No collision: legs. Seen obliquely, both legs come from one vertex;
            # at a non-convex vertex the leg extends the cut-off line.
            if s < 0.0 and dist_sq_line <= r_sq:
                if not CVX[o1]:
                    continue
                o2 = o1
                leg1 = math.sqrt(dist_sq1 - r_sq)
                llx = (r1x * leg1 - r1y * r) / dist_sq1
                lly = (r1x * r + r1y * leg1) / dist_sq1
                rlx = (r1x * leg1 + r1y * r) / dist_sq1
                rly = (-r1x * r + r1y * leg1) / dist_sq1
            elif s > 1.0 and dist_sq_line <= r_sq:
                if not CVX[o2]:
                    continue
                o1 = o2
                leg2 = math.sqrt(dist_sq2 - r_sq)
                llx = (r2x * leg2 - r2y * r) / dist_sq2
                lly = (r2x * r + r2y * leg2) / dist_sq2
                rlx = (r2x * leg2 + r2y * r) / dist_sq2
                rly = (-r2x * r + r2y * leg2) / dist_sq2
            else:
                if CVX[o1]:
                    leg1 = math.sqrt(dist_sq1 - r_sq)
                    llx = (r1x * leg1 - r1y * r) / dist_sq1
                    lly = (r1x * r + r1y * leg1) / dist_sq1
                else:
                    llx = -U[o1, 0]
                    lly = -U[o1, 1]
                if CVX[o2]:
                    leg2 = math.sqrt(dist_sq2 - r_sq)
                    rlx = (r2x * leg2 + r2y * r) / dist_sq2
                    rly = (-r2x * r + r2y * leg2) / dist_sq2
                else:
                    rlx = U[o1, 0]
                    rly = U[o1, 1]
            # A leg pointing into the neighbouring edge is replaced by that edge ("foreign" leg).
            left_nb = PRV[o1]
            left_foreign = False
            right_foreign = False
            if CVX[o1] and det(llx, lly, -U[left_nb, 0], -U[left_nb, 1]) >= 0.0:
                llx = -U[left_nb, 0]
                lly = -U[left_nb, 1]
                left_foreign = True
            if CVX[o2] and det(rlx, rly, U[o2, 0], U[o2, 1]) <= 0.0:
                rlx = U[o2, 0]
                rly = U[o2, 1]
                right_foreign = True
            lcx = inv_t * (P[o1, 0] - px)
            lcy = inv_t * (P[o1, 1] - py)
            rcx = inv_t * (P[o2, 0] - px)
            rcy = inv_t * (P[o2, 1] - py)
            cvx_ = rcx - lcx
            cvy_ = rcy - lcy
            same = o1 == o2
            t = 0.5 if same else ((vx - lcx) * cvx_ + (vy - lcy) * cvy_) / (cvx_ * cvx_ + cvy_ * cvy_)
            t_left = (vx - lcx) * llx + (vy - lcy) * lly
            t_right = (vx - rcx) * rlx + (vy - rcy) * rly
            if (t < 0.0 and t_left < 0.0) or (same and t_left < 0.0 and t_right < 0.0):
                # Project on the left cut-off circle.
                wx = vx - lcx
                wy = vy - lcy
                wl = math.sqrt(wx * wx + wy * wy)
                wx /= wl
                wy /= wl
                lines[n, 0] = lcx + r * inv_t * wx
                lines[n, 1] = lcy + r * inv_t * wy
                lines[n, 2] = wy
                lines[n, 3] = -wx
                n += 1
                continue
            if t > 1.0 and t_right < 0.0:
                # Project on the right cut-off circle.
                wx = vx - rcx
                wy = vy - rcy
                wl = math.sqrt(wx * wx + wy * wy)
                wx /= wl
                wy /= wl
                lines[n, 0] = rcx + r * inv_t * wx
                lines[n, 1] = rcy + r * inv_t * wy
                lines[n, 2] = wy
                lines[n, 3] = -wx
                n += 1
                continue
            # Project on the left leg, right leg or cut-off line, whichever is closest.
            d_cut = (math.inf if (t < 0.0 or t > 1.0 or same)
                     else (vx - lcx - t * cvx_) ** 2 + (vy - lcy - t * cvy_) ** 2)
            d_left = math.inf if t_left < 0.0 else (vx - lcx - t_left * llx) ** 2 + (vy - lcy - t_left * lly) ** 2
            d_right = math.inf if t_right < 0.0 else (vx - rcx - t_right * rlx) ** 2 + (vy - rcy - t_right * rly) ** 2
            if d_cut <= d_left and d_cut <= d_right:
                dx = -U[o1, 0]
                dy = -U[o1, 1]
                ox = lcx
                oy = lcy
            elif d_left <= d_right:
                if left_foreign:
                    redo |= _delegate(left_nb, n_nb, cand_d, cand_e)
                    continue
                dx = llx
                dy = lly
                ox = lcx
                oy = lcy
            else:
                if right_foreign:
                    redo |= _delegate(o2, n_nb, cand_d, cand_e)
                    continue
                dx = -rlx
                dy = -rly
                ox = rcx
                oy = rcy
            lines[n, 0] = ox + r * inv_t * (-dy)
            lines[n, 1] = oy + r * inv_t * dx
            lines[n, 2] = dx
            lines[n, 3] = dy
            n += 1
    return n


@nb.njit(cache=True, inline="always")
def agent_lines(b, i, pos, vel, radius, active, n_agents, neighbor_dist, max_neighbors, th, dt,
                 lines, n, nb_d, nb_j, on_grid, robot, robot_share):
    """Append the agent ORCA lines of agent ``i`` (rows of one batch element); returns the new count.

    ``nb_d`` / ``nb_j`` are :func:`~falcon.sim.crowd.orca_neighbors.neighbor_scratch`; where
    ``on_grid`` they hold this batch element's grid (``build_grid``), which gives the scan's neighbours.
    Against agent ``robot`` (-1: none) the agent takes ``robot_share`` of the avoiding, not ORCA's half.
    """
    px = pos[b, i, 0]
    py = pos[b, i, 1]
    n_nb = 0
    if max_neighbors > 0:
        if on_grid:
            n_nb = grid_neighbors(b, i, pos, n_agents, neighbor_dist, max_neighbors, nb_d, nb_j)
        else:
            n_nb = scan_neighbors(b, i, pos, active, n_agents, neighbor_dist, max_neighbors, nb_d, nb_j)
    inv_th = 1.0 / th
    for q in range(n_nb):
        j = nb_j[q]
        rpx = pos[b, j, 0] - px
        rpy = pos[b, j, 1] - py
        rvx = vel[b, i, 0] - vel[b, j, 0]
        rvy = vel[b, i, 1] - vel[b, j, 1]
        dist_sq = rpx * rpx + rpy * rpy
        cr = radius[b, i] + radius[b, j]
        cr_sq = cr * cr
        if dist_sq > cr_sq:
            wx = rvx - inv_th * rpx
            wy = rvy - inv_th * rpy
            wl_sq = wx * wx + wy * wy
            dot1 = wx * rpx + wy * rpy
            if dot1 < 0.0 and dot1 * dot1 > cr_sq * wl_sq:
                # Project on the cut-off circle.
                wl = math.sqrt(wl_sq)
                uwx = wx / wl
                uwy = wy / wl
                dx = uwy
                dy = -uwx
                ux = (cr * inv_th - wl) * uwx
                uy = (cr * inv_th - wl) * uwy
            else:
                # Project on the nearer leg.
                leg = math.sqrt(dist_sq - cr_sq)
                if det(rpx, rpy, wx, wy) > 0.0:
                    dx = (rpx * leg - rpy * cr) / dist_sq
                    dy = (rpx * cr + rpy * leg) / dist_sq
                else:
                    dx = -(rpx * leg + rpy * cr) / dist_sq
                    dy = -(-rpx * cr + rpy * leg) / dist_sq
                dot2 = rvx * dx + rvy * dy
                ux = dot2 * dx - rvx
                uy = dot2 * dy - rvy
        else:
            # Overlapping: the cut-off circle of one time step.
            inv_dt = 1.0 / dt
            wx = rvx - inv_dt * rpx
            wy = rvy - inv_dt * rpy
            wl = math.sqrt(wx * wx + wy * wy)
            uwx = wx / wl
            uwy = wy / wl
            dx = uwy
            dy = -uwx
            ux = (cr * inv_dt - wl) * uwx
            uy = (cr * inv_dt - wl) * uwy
        share = robot_share if robot >= 0 and j == robot else 0.5  # robot: a constant -1 in the blind kernels
        lines[n, 0] = vel[b, i, 0] + share * ux
        lines[n, 1] = vel[b, i, 1] + share * uy
        lines[n, 2] = dx
        lines[n, 3] = dy
        n += 1
    return n

"""The robot as one more agent in the humans' ORCA (``env.humans_see_robot=orca``).

The crowd keeps the robot in the last ORCA slot of each sub-environment (it is
not moved by the crowd). A human who sees it takes ``share`` of the avoiding
(``env.robot_responsibility``; ORCA's reciprocal 0.5 between humans); a
distracted human (``env.distracted_fraction``) does not count it as a neighbour.
"""

from __future__ import annotations

import numba as nb

from falcon.sim.crowd.orca import _orca_env


@nb.njit(cache=True, inline="always")
def orca_humans(b, m_humans, orca_state, new_vel, feasible, robot, set_ids, obst, params, with_grid, with_robot):
    """ORCA of sub-environment ``b``; distracted humans solve it without the robot (slot ``m_humans``).

    ``with_grid`` and ``with_robot`` are compile-time constants of the calling kernel: without the
    robot this is one plain ORCA call (counting the robot's watchers cost the 6-human crowd step
    ~10 %, measured on this machine).

    ``robot`` = (distracted, share, seen_vel, seen_feasible): the humans who see the
    robot are solved first and kept in ``seen_*`` while the rest are solved again
    with the robot's slot inactive, so that they do not count it as a neighbour.
    """
    pos, vel, pref, radius, max_speed, active = orca_state
    distracted, share, seen_vel, seen_feasible = robot
    slot = m_humans if with_robot else -1
    seers = 0
    ignorers = 0
    if with_robot and active[b, slot]:
        for m in range(m_humans):
            if active[b, m]:
                if distracted[b, m]:
                    ignorers += 1
                else:
                    seers += 1
    passes = 2 if ignorers > 0 and seers > 0 else 1
    for k in range(passes):  # one call site: the inlined ORCA kernel is compiled once
        if k == 1:
            for m in range(m_humans):
                seen_vel[b, m, 0] = new_vel[b, m, 0]
                seen_vel[b, m, 1] = new_vel[b, m, 1]
                seen_feasible[b, m] = feasible[b, m]
        if ignorers > 0 and k == passes - 1:
            active[b, slot] = False
        _orca_env(b, pos, vel, pref, radius, max_speed, active, set_ids, obst, params, new_vel, feasible, slot, share,
                  with_grid)
    if ignorers == 0:
        return
    active[b, slot] = True
    if passes == 2:
        for m in range(m_humans):
            if not distracted[b, m]:
                new_vel[b, m, 0] = seen_vel[b, m, 0]
                new_vel[b, m, 1] = seen_vel[b, m, 1]
                feasible[b, m] = seen_feasible[b, m]

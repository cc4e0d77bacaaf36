"""ORCA between agents: behaviour, invariants, and (when installed) step-by-step agreement with RVO2."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from falcon.sim.crowd.orca import OrcaParams, advance_positions, orca_step
from falcon.sim.crowd.orca_lp import solve
from falcon.errors import FalconInputError

DT = 0.25


def simulate(pos, goals, radius, max_speed, steps, params=OrcaParams(), obstacles=None, perturb=0.0, seed=0):
    """Run ORCA towards goals (RVO2 example behaviour: pref = goal vector clipped to max speed).

    ``perturb`` (m/s) adds RVO2's Circle-example jitter to the preferred velocities,
    which breaks the deadlock of perfectly symmetric set-ups.
    """
    rng = np.random.default_rng(seed)
    pos = np.array(pos, dtype=float)
    vel = np.zeros_like(pos)
    radius = np.broadcast_to(radius, pos.shape[:-1])
    max_speed = np.broadcast_to(max_speed, pos.shape[:-1])
    traj = [pos.copy()]
    for _ in range(steps):
        to_goal = goals - pos
        dist = np.linalg.norm(to_goal, axis=-1, keepdims=True)
        pref = np.where(dist > max_speed[..., None] * DT, to_goal / np.maximum(dist, 1e-12) * max_speed[..., None],
                        to_goal / DT)
        ang = rng.uniform(0, 2 * np.pi, pos.shape[:-1])
        pref = pref + perturb * rng.uniform(0, 1, pos.shape[:-1])[..., None] * np.stack([np.cos(ang), np.sin(ang)], -1)
        vel = orca_step(pos, vel, pref, radius, max_speed, None, obstacles, params)
        pos = advance_positions(pos, vel, DT)
        traj.append(pos.copy())
    return np.stack(traj)


def min_pair_gap(traj, radius):
    """Smallest (distance - r_i - r_j) over all pairs and times."""
    d = np.linalg.norm(traj[:, :, None] - traj[:, None, :], axis=-1)
    n = traj.shape[1]
    r = np.broadcast_to(radius, (n,))
    gap = d - (r[:, None] + r[None, :])
    gap[:, np.arange(n), np.arange(n)] = np.inf
    return gap.min()


def test_no_neighbours_returns_pref_velocity():
    pref = np.array([[0.3, -0.4]])
    new = orca_step(np.zeros((1, 2)), np.zeros((1, 2)), pref, 0.3, 1.0)
    np.testing.assert_allclose(new, pref, atol=1e-12)


def test_pref_above_max_speed_is_scaled():
    pref = np.array([[3.0, 4.0]])
    new = orca_step(np.zeros((1, 2)), np.zeros((1, 2)), pref, 0.3, 1.5)
    np.testing.assert_allclose(new, pref / 5.0 * 1.5, atol=1e-12)


def test_far_agents_do_not_interact():
    pos = np.array([[0.0, 0.0], [50.0, 0.0]])
    pref = np.array([[1.0, 0.0], [-1.0, 0.0]])
    new = orca_step(pos, np.zeros((2, 2)), pref, 0.3, 1.0, params=OrcaParams(neighbor_dist=10.0))
    np.testing.assert_allclose(new, pref, atol=1e-12)


def test_head_on_with_lateral_offset_pass_without_overlap():
    pos = np.array([[-4.0, 0.05], [4.0, -0.05]])
    goals = np.array([[4.0, 0.05], [-4.0, -0.05]])
    traj = simulate(pos, goals, 0.3, 1.0, steps=80)
    assert min_pair_gap(traj, 0.3) > -1e-6
    np.testing.assert_allclose(traj[-1], goals, atol=0.05)
    # They swerve to opposite sides: the agent starting above passes above.
    crossing = np.argmin(np.abs(traj[:, 0, 0] - traj[:, 1, 0]))
    assert traj[crossing, 0, 1] > traj[crossing, 1, 1] + 0.55


def test_symmetric_circle_is_collision_free_and_arrives():
    # RVO2's Circle scenario. Denser rings (16 agents of 0.3 m here) jam in the middle,
    # the 2D programs become infeasible and agents overlap, in RVO2 as well.
    n, ring = 8, 5.0
    ang = 2 * np.pi * np.arange(n) / n
    pos = ring * np.stack([np.cos(ang), np.sin(ang)], 1)
    traj = simulate(pos, -pos, 0.3, 1.0, steps=160, perturb=1e-2)
    assert min_pair_gap(traj, 0.3) > -1e-6
    np.testing.assert_allclose(traj[-1], -pos, atol=0.1)


def test_inactive_agents_neither_move_nor_constrain():
    pos = np.array([[0.0, 0.0], [0.7, 0.0]])
    pref = np.array([[1.0, 0.0], [0.0, 1.0]])
    active = np.array([True, False])
    new = orca_step(pos, np.zeros((2, 2)), pref, 0.3, 1.0, active)
    np.testing.assert_allclose(new, [[1.0, 0.0], [0.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(advance_positions(pos, new, DT, active), [[0.25, 0.0], [0.7, 0.0]])


def test_batch_elements_are_independent():
    rng = np.random.default_rng(3)
    pos = rng.uniform(-2, 2, (5, 4, 2))
    pref = rng.normal(0, 1, (5, 4, 2))
    batched = orca_step(pos, np.zeros_like(pos), pref, 0.2, 1.0)
    for b in range(5):
        np.testing.assert_allclose(batched[b], orca_step(pos[b], np.zeros((4, 2)), pref[b], 0.2, 1.0), atol=1e-12)
    threaded = orca_step(pos, np.zeros_like(pos), pref, 0.2, 1.0, parallel=True)
    np.testing.assert_array_equal(threaded, batched)


def test_lp3_minimises_worst_violation():
    # Two contradictory agent lines: v_x <= -0.5 and v_x >= 0.5; the least-bad is v_x = 0.
    lines = np.array([[-0.5, 0.0, 0.0, 1.0], [0.5, 0.0, 0.0, -1.0]])
    v = solve(lines, 0, 2.0, np.array([1.0, 0.3]))
    assert abs(v[0]) < 1e-9


def test_bad_params_raise_one_clear_error():
    with pytest.raises(FalconInputError, match="time_horizon"):
        OrcaParams(time_horizon=0.0)
    with pytest.raises(FalconInputError, match="vel"):
        orca_step(np.zeros((2, 2)), np.zeros((3, 2)), np.zeros((2, 2)), 0.3, 1.0)


@st.composite
def crowd_states(draw):
    """Random non-overlapping agents with random velocities (within their max speed) and preferences."""
    seed = draw(st.integers(0, 2**31 - 1))
    n = draw(st.integers(2, 8))
    rng = np.random.default_rng(seed)
    radius = rng.uniform(0.15, 0.4, n)
    pos = np.zeros((n, 2))
    for i in range(n):
        for _ in range(200):
            p = rng.uniform(-2.5, 2.5, 2)
            if i == 0 or (np.linalg.norm(pos[:i] - p, axis=1) > radius[:i] + radius[i] + 1e-3).all():
                break
        pos[i] = p
    max_speed = rng.uniform(0.3, 1.5, n)
    vel = rng.normal(0, 1, (n, 2))
    vel *= (max_speed * rng.uniform(0, 1, n) / np.linalg.norm(vel, axis=1))[:, None]
    pref = rng.normal(0, 1.5, (n, 2))
    return pos, vel, pref, radius, max_speed


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(crowd_states())
def test_property_speed_bound_and_no_new_overlap(state):
    pos, vel, pref, radius, max_speed = state
    ok = (np.linalg.norm(pos[:, None] - pos[None], axis=-1) > radius[:, None] + radius[None]) | np.eye(len(pos), dtype=bool)
    if not ok.all():
        return  # placement failed to separate them; nothing to check
    params = OrcaParams(neighbor_dist=20.0, max_neighbors=10, time_horizon=2.0, time_step=DT)
    new, feasible = orca_step(pos, vel, pref, radius, max_speed, params=params, return_feasible=True)
    assert (np.linalg.norm(new, axis=1) <= max_speed * (1 + 1e-9) + 1e-12).all()
    after = advance_positions(pos, new, DT)
    gap = np.linalg.norm(after[:, None] - after[None], axis=-1) - (radius[:, None] + radius[None])
    both = feasible[:, None] & feasible[None]
    np.fill_diagonal(gap, np.inf)
    # ORCA's guarantee: two agents whose 2D programs were feasible cannot collide within the horizon.
    assert (gap[both] > -1e-9).all()


def test_infeasible_dense_crowd_falls_back_without_exceeding_speed():
    rng = np.random.default_rng(0)
    ang = np.linspace(0, 2 * np.pi, 7)[:-1]
    pos = np.concatenate([[[0.0, 0.0]], 0.62 * np.stack([np.cos(ang), np.sin(ang)], 1)])
    vel = -pos * 2.0  # everyone rushing inwards
    new, feasible = orca_step(pos, vel, rng.normal(0, 1, pos.shape), 0.3, 1.0, return_feasible=True)
    assert not feasible.all()
    assert (np.linalg.norm(new, axis=1) <= 1.0 + 1e-9).all()


# --- optional cross-check against the RVO2 C++ library (pip package ``pyrvo``) -------------------

def test_matches_rvo2_step_by_step():
    pyrvo = pytest.importorskip("pyrvo", reason="RVO2 binding (pyrvo) not installed")
    from falcon.sim.crowd.obstacles import ObstacleSet

    rng = np.random.default_rng(7)
    errors = []
    for _ in range(12):
        polys = [np.array([[-5, -5], [-5, 5], [5, 5], [5, -5]], float)]  # clockwise enclosing room
        for _ in range(rng.integers(1, 5)):
            c, (w, h) = rng.uniform(-3.5, 3.5, 2), rng.uniform(0.3, 1.5, 2)
            polys.append(c + np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2)
        a = rng.uniform(-4, 4, 2)
        polys.append(np.array([a, a + rng.uniform(-2, 2, 2)]))  # two-sided segment
        c = rng.uniform(-3, 3, 2)
        polys.append(c + np.array([[0, 0], [1.5, 0], [1.5, 0.4], [0.4, 0.4], [0.4, 1.5], [0, 1.5]]))  # non-convex L
        polys = [p.astype(np.float32).astype(np.float64) for p in polys]
        params = OrcaParams(neighbor_dist=float(np.float32(rng.uniform(1, 6))), max_neighbors=int(rng.integers(1, 8)),
                            time_horizon=float(np.float32(rng.uniform(0.5, 4))),
                            time_horizon_obst=float(np.float32(rng.uniform(0.3, 3))), time_step=DT)
        sim = pyrvo.RVOSimulator(DT, params.neighbor_dist, params.max_neighbors, params.time_horizon,
                                 params.time_horizon_obst, 0.3, 1.0)
        for p in polys:
            sim.add_obstacle([tuple(map(float, v)) for v in p])
        sim.process_obstacles()
        obstacles = ObstacleSet.from_polygons(polys)
        n = 8
        radius = rng.uniform(0.2, 0.4, n).astype(np.float32).astype(float)
        max_speed = rng.uniform(0.5, 1.5, n).astype(np.float32).astype(float)
        goals = rng.uniform(-4.5, 4.5, (n, 2))
        for p, r, s in zip(rng.uniform(-4.5, 4.5, (n, 2)), radius, max_speed):
            sim.add_agent(tuple(p), params.neighbor_dist, params.max_neighbors, params.time_horizon,
                          params.time_horizon_obst, float(r), float(s), (0.0, 0.0))
        for _ in range(40):
            pos = np.array([sim.get_agent_position(i).to_tuple() for i in range(n)])
            vel = np.array([sim.get_agent_velocity(i).to_tuple() for i in range(n)])
            to_goal = goals - pos
            dist = np.linalg.norm(to_goal, axis=1, keepdims=True)
            pref = (np.where(dist > 1, to_goal / dist, to_goal) * max_speed[:, None]).astype(np.float32).astype(float)
            for i in range(n):
                sim.set_agent_pref_velocity(i, tuple(pref[i]))
            sim.do_step()
            ref = np.array([sim.get_agent_velocity(i).to_tuple() for i in range(n)])
            ours = orca_step(pos, vel, pref, radius, max_speed, obstacles=obstacles, params=params)
            errors.append(np.abs(ref - ours).max(axis=1))
    errors = np.concatenate(errors)
    # Same state in, same velocity out to float32 precision; the rare exceptions are agents
    # touching a wall or each other to within float32 resolution, where RVO2's float32
    # and our float64 take different (equally valid) branches.
    assert np.median(errors) < 1e-6
    assert np.mean(errors < 1e-4) > 0.998

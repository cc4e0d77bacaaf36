"""SPEC §8 metrics on hand-made trajectories, and the batched accumulator against them."""

from __future__ import annotations

import numpy as np
import pytest

from falcon.sim import metrics as M
from falcon.errors import FalconInputError


def straight_run(n_forward=20, step=0.25):
    """Positions of a robot walking straight along +x, one forward step per action."""
    xs = np.arange(n_forward + 1) * step
    return np.stack([xs, np.zeros_like(xs)], axis=-1)


def test_straight_optimal_run_scores_one():
    pos = straight_run()
    length = M.path_length(pos)
    assert length == pytest.approx(5.0)
    s = M.is_success(True, 0.1)
    assert M.spl(s, 5.0, length) == pytest.approx(1.0)
    assert M.stl(s, 5.0, 20, robot_speed=1.0, dt=0.25) == pytest.approx(1.0)
    # the 20 forward steps and the final STOP: T = 21 * 0.25 s, the STOP counted
    assert M.stl(s, 5.0, 21, robot_speed=1.0, dt=0.25) == pytest.approx(20 / 21)


def test_detours_and_slowness_lower_spl_and_stl():
    assert M.spl(True, 5.0, 10.0) == pytest.approx(0.5)
    # 4 turns take time without moving: T = 24 * 0.25 = 6 s against T* = 5 s.
    assert M.stl(True, 5.0, 24) == pytest.approx(5.0 / 6.0)
    # A walk shorter than the optimum (cannot happen for real) is capped at 1.
    assert M.spl(True, 5.0, 4.0) == pytest.approx(1.0)


def test_failure_scores_zero():
    assert not M.is_success(True, 0.2)  # strictly below 0.2 m
    assert not M.is_success(False, 0.0)  # no STOP, no success
    assert M.spl(False, 5.0, 5.0) == 0.0 and M.stl(False, 5.0, 20) == 0.0


def test_psc_counts_steps_with_every_human_far():
    # 4 steps, 2 humans; human 1 is absent (masked) and its bogus distance must not count.
    dist = np.array([[2.0, 0.1], [0.9, 0.1], [1.0, 0.1], [0.5, 0.1]])
    mask = np.array([True, False])
    safe = M.safe_steps(dist, mask)
    assert safe == 2  # steps 0 and 2 (1.0 m counts as compliant)
    assert M.psc(safe, 4) == pytest.approx(0.5)
    assert M.psc(0, 0) == 1.0
    no_humans = M.safe_steps(dist, np.zeros(2, bool))
    assert M.psc(no_humans, 4) == 1.0


def test_h_coll_on_touch():
    far = np.array([[3.0], [2.0], [1.0]])
    touch = np.array([[3.0], [0.54], [1.0]])
    mask = np.ones(1, bool)
    assert M.human_collision(far, mask) == 0.0
    assert M.human_collision(touch, mask) == 1.0
    assert M.human_collision(touch, np.zeros(1, bool)) == 0.0


def test_batched_with_padding():
    pos = np.stack([straight_run(4), straight_run(4)])  # (2, 5, 2)
    step_mask = np.array([[True] * 4, [True, True, False, False]])
    np.testing.assert_allclose(M.path_length(pos, step_mask), [1.0, 0.5])
    dist = np.full((2, 4, 3), 5.0)
    dist[1, 3, 0] = 0.1  # a padded step: ignored
    mask = np.ones((2, 3), bool)
    np.testing.assert_array_equal(M.safe_steps(dist, mask, step_mask=step_mask), [4, 2])
    np.testing.assert_array_equal(M.human_collision(dist, mask, step_mask=step_mask), [0.0, 0.0])
    np.testing.assert_allclose(M.spl([True, False], [1.0, 1.0], [1.0, 0.5]), [1.0, 0.0])


def test_accumulator_matches_the_functions():
    rng = np.random.default_rng(0)
    b, t, m = 3, 12, 4
    pos = np.cumsum(rng.normal(scale=0.2, size=(b, t + 1, 2)), axis=1)
    dist = rng.uniform(0.3, 3.0, size=(b, t, m))
    hmask = rng.random((b, m)) < 0.7
    acc = M.EpisodeMetricsAccumulator(b)
    acc.reset(np.ones(b, bool), pos[:, 0], np.full(b, 1.5))
    for k in range(t):
        acc.update(pos[:, k + 1], dist[:, k], hmask, collided=np.zeros(b, bool))
    success = np.array([True, False, True])
    got = acc.values(success)
    length = M.path_length(pos)
    np.testing.assert_allclose(got["path_length"], length)
    np.testing.assert_allclose(got["spl"], M.spl(success, 1.5, length))
    np.testing.assert_allclose(got["stl"], M.stl(success, 1.5, t))  # every step, the last (STOP) included
    np.testing.assert_allclose(got["psc"], M.psc(M.safe_steps(dist, hmask), t))
    np.testing.assert_allclose(got["h_coll"], M.human_collision(dist, hmask))
    np.testing.assert_array_equal(got["num_steps"], [t] * b)
    assert set(got) == set(M.METRICS)


def test_accumulator_partial_reset_inactive_and_swept_flag():
    acc = M.EpisodeMetricsAccumulator(2)
    acc.reset(np.ones(2, bool), np.zeros((2, 2)), np.array([1.0, 1.0]))
    far = np.full((2, 1), 5.0)
    hm = np.ones((2, 1), bool)
    acc.update(np.array([[0.25, 0.0], [0.25, 0.0]]), far, hm, collided=np.array([False, True]))
    v = acc.values(np.zeros(2, bool))
    np.testing.assert_array_equal(v["h_coll"], [0.0, 1.0])  # the swept flag counts though distances are far
    # env 1 restarts; env 0 is inactive (already done) for one step and keeps its sums.
    acc.reset(np.array([False, True]), np.array([[0.0, 0.0], [7.0, 7.0]]), np.array([1.0, 2.0]))
    acc.update(np.array([[9.0, 9.0], [7.25, 7.0]]), far, hm, active=np.array([False, True]))
    v = acc.values(np.zeros(2, bool))
    np.testing.assert_allclose(v["path_length"], [0.25, 0.25])
    np.testing.assert_array_equal(v["num_steps"], [1, 1])
    np.testing.assert_array_equal(v["h_coll"], [0.0, 0.0])


def test_config_validated():
    with pytest.raises(FalconInputError, match="dt"):
        M.MetricsConfig(dt=0.0)
    with pytest.raises(FalconInputError, match="success_distance"):
        M.MetricsConfig(success_distance=-1)

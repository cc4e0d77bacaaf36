"""Resets do not plan: every episode's goal field and humans' paths are prepared when the simulator is built."""

from __future__ import annotations

import numpy as np
import pytest

from falcon.envs.make_env import make_base_env
from falcon.sim.navigation.navgrid import NavGrid
from tests.env_fixtures import tiny_config, tiny_data_dir, tiny_world  # noqa: F401 (fixtures)


def test_resets_after_construction_neither_plan_nor_march(tiny_world, tiny_data_dir, monkeypatch):  # noqa: F811
    env = make_base_env(tiny_config(tiny_data_dir, num_envs=4, max_humans=6), world=tiny_world, seed=0)
    sim = env.sim
    assert sim.episode_cache.all_fit
    expected = {}
    for k in range(len(tiny_world.episodes)):  # every episode's field is in the pool, equal to a fresh one
        grid = tiny_world.navgrids[tiny_world.episode_scene[k]]
        row = sim.episode_cache.row(k, np.zeros(0, np.int64))
        field = grid.geodesic_field(tiny_world.episodes[k].goal)
        np.testing.assert_array_equal(sim.episode_cache.pool[row, : field.size], field.ravel())
        expected[k] = [sim.crowd._plan(grid, w) for w in tiny_world.episodes[k].human_waypoints[:6]]

    def refuse(*_args, **_kwargs):
        raise AssertionError("a reset planned a path or marched a field")

    monkeypatch.setattr(NavGrid, "shortest_path", refuse)
    monkeypatch.setattr(NavGrid, "geodesic_field", refuse)
    gen = np.random.default_rng(0)
    humans = 0
    sim.reset()
    for _ in range(30):
        sim.reset(gen.random(4) < 0.6)
        sim.step(gen.integers(1, 4, size=4))
        for i in range(4):  # the humans walk the prepared paths
            k = int(sim.episode_index[i])
            for h, (a, b) in enumerate(expected[k]):
                np.testing.assert_array_equal(sim.crowd.path[i, h, : len(a) + len(b)], np.concatenate([a, b]))
                humans += 1
    assert humans > 0


def test_a_budget_too_small_for_every_field_leaves_them_to_first_use(tiny_world, tiny_data_dir, monkeypatch):  # noqa: F811
    calls = []
    original = NavGrid.geodesic_field
    monkeypatch.setattr(NavGrid, "geodesic_field", lambda self, goal: calls.append(1) or original(self, goal))
    env = make_base_env(tiny_config(tiny_data_dir, num_envs=2, episode_cache_mib=0), world=tiny_world, seed=0)
    assert calls == [] and not env.sim.episode_cache.all_fit
    env.sim.reset()
    assert len(calls) == 2  # the two episodes drawn


@pytest.mark.parametrize("value", [-1, "big", True])
def test_an_impossible_cache_budget_is_one_clear_error(tiny_data_dir, value):  # noqa: F811
    from falcon.errors import FalconInputError

    with pytest.raises(FalconInputError, match="env.episode_cache_mib"):
        tiny_config(tiny_data_dir, episode_cache_mib=value).validate()

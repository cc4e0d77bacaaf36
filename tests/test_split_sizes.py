"""Built-in split sizes large enough for error bars, a frozen train split, and halls as hard as homes."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from falcon.sim.episodes.datasets import BUILTIN, CASTLE_SCENE_ID, DatasetOptions, _split_plan, load_dataset
from falcon.sim.navigation.navgrid import build_navgrid
from falcon.sim.scenes.procedural import generate_layout, generate_scene

# md5 of the default train manifest the shipped start was trained on (~/.cache/falcon-socialnav/.../train/manifest.json).
TRAIN_MANIFEST_MD5 = "1dba6c36f630557b6e9078110ed02a7b"


def plan(name, split, **options):
    return _split_plan(name, split, DatasetOptions(**options))


def procedural_scenes(p):
    return [s for s in p["scenes"] if s["family"] != "castle"]


@pytest.mark.parametrize(("name", "split", "episodes", "scenes"), [
    ("social-proc-home", "val", 200, 8),
    ("social-proc-home", "test", 500, 20),
    ("social-proc-hall", "test", 300, 12),
])
def test_default_splits_are_large_enough_for_error_bars(name, split, episodes, scenes):
    p = plan(name, split)
    assert len(p["scenes"]) * p["episodes_per_scene"] >= episodes
    assert len(p["scenes"]) >= scenes


def test_hall_test_has_eleven_halls_and_the_castle():
    p = plan("social-proc-hall", "test")
    assert [s["family"] for s in p["scenes"]] == ["hall"] * 11 + ["castle"]
    assert p["scenes"][-1]["scene_id"] == CASTLE_SCENE_ID


def test_train_plan_is_the_one_the_shipped_start_was_trained_on():
    manifest = (json.dumps(plan("social-proc-home", "train"), indent=2, sort_keys=True) + "\n").encode()
    assert hashlib.md5(manifest).hexdigest() == TRAIN_MANIFEST_MD5
    assert BUILTIN["social-proc-home"]["train"].sampler == {}


def test_larger_splits_start_with_the_scenes_of_smaller_ones():
    small, large = plan("social-proc-home", "test", num_scenes=4), plan("social-proc-home", "test")
    assert large["scenes"][:4] == small["scenes"]


def test_hall_episodes_span_twice_the_home_geodesic_range():
    home, hall = plan("social-proc-home", "test")["sampler"], plan("social-proc-hall", "test")["sampler"]
    assert hall["min_geodesic"] >= 2 * home["min_geodesic"] and hall["max_geodesic"] >= 2 * home["max_geodesic"]
    assert hall["population"] == home["population"]  # SPEC §3's humans per area for both datasets


def test_a_caller_sampler_option_wins_over_the_split_default():
    s = plan("social-proc-hall", "test", sampler={"max_geodesic": 30.0})["sampler"]
    assert s["max_geodesic"] == 30.0 and s["min_geodesic"] == BUILTIN["social-proc-hall"]["test"].sampler["min_geodesic"]


def test_hall_split_builds_with_long_episodes(tmp_path):
    _, episodes = load_dataset("social-proc-hall", "test", root=tmp_path, num_scenes=1, episodes_per_scene=3,
                               include_castle=False)
    assert len(episodes) == 3 and all(6.0 <= e.geodesic_distance <= 24.0 for e in episodes)


@pytest.fixture(scope="module")
def hall_test_seeds():
    return [s["seed"] for s in procedural_scenes(plan("social-proc-hall", "test"))[:3]]


def test_halls_are_rooms_behind_ordinary_doors(hall_test_seeds):
    for seed in hall_test_seeds:
        layout = generate_layout("hall", seed)
        doors = [d1 - d0 for w in layout.plan.walls for d0, d1 in w.doors]
        assert len(layout.plan.rooms) >= 2 and doors and max(doors) <= 1.2, (seed, doors)


def test_hall_floor_is_as_narrow_as_a_home_floor(hall_test_seeds):
    # Open halls (generator 1) had a median clearance of 1.0-1.4 m; homes and offices have 0.58-0.68 m.
    for seed in hall_test_seeds:
        grid = build_navgrid(generate_scene("hall", seed).mesh, cell=0.05, robot_radius=0.25)
        clearance = grid.clearance[grid.navigable]
        assert np.median(clearance) <= 0.6 and np.mean(clearance < 1.0) >= 0.8, seed


def test_aisle_rows_leave_aisles_walkways_and_columns_clear():
    from falcon.sim.scenes.aisles import DEFAULT_RANGES as R, aisle_rows

    column = (9.0, 5.0, 9.5, 5.5)
    rows = aisle_rows(np.random.default_rng(3), (0.0, 0.0, 20.0, 12.0), keep_clear=[column], gap=0.6)
    rects = np.array([r for r, _ in rows])
    assert len(rows) >= 6
    assert rects[:, :2].min() >= R.margin[0] and rects[:, 2].max() <= 20.0 - R.margin[0]
    assert rects[:, 3].max() <= 12.0 - R.margin[0]
    assert not any(r[0] < column[2] + 0.6 and column[0] < r[2] + 0.6 and r[1] < column[3] + 0.6
                   and column[1] < r[3] + 0.6 for r in rects)
    starts = np.unique(rects[:, 1].round(6))  # rows run along x, the longer side
    aisles = np.diff(starts) - (rects[0, 3] - rects[0, 1])
    assert len(starts) >= 2 and np.all((aisles >= R.aisle[0] - 1e-9) & (aisles <= R.aisle[1] + 1e-9))
    assert all(R.height[0] <= h <= R.height[1] for _, h in rows)


def test_aisle_docstring_example_runs():
    import doctest

    from falcon.sim.scenes import aisles

    result = doctest.testmod(aisles)
    assert result.attempted >= 2 and result.failed == 0

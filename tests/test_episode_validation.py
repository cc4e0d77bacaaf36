"""Episode files from anywhere: scene_id stays inside the scenes folder; every number is range-checked at load."""

from __future__ import annotations

import copy
import doctest
import gzip
import json
import math
import os
import shutil

import numpy as np
import pytest

import falcon.sim.scenes.loading as loading
from episode_files import ROOMS_ID, file_up_index, make_scenes_dir, valid_records, write_records
from falcon.cli.data import main as data_main
from falcon.cli.eval import main as eval_main
from falcon.errors import FalconInputError
from falcon.sim.episodes import records, scene_ids
from falcon.sim.episodes.episode_sampler import EpisodeSamplerConfig
from falcon.sim.episodes.episodes import FLOOR_TOLERANCE, load_episodes


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """``(root, scenes_dir, records)``: root holds scenes/ and outside/ (a copy of the scene outside the folder)."""
    root = tmp_path_factory.mktemp("episode-validation")
    scenes = make_scenes_dir(root / "scenes")
    (root / "outside").mkdir()
    shutil.copy(scenes / ROOMS_ID, root / "outside" / "x.glb")
    return root, scenes, valid_records(scenes)


@pytest.fixture(scope="module")
def up(world) -> int:
    return file_up_index(world[1])


def one_error(path, scenes_dir) -> FalconInputError:
    with pytest.raises(FalconInputError) as info:
        load_episodes(path, scenes_dir)
    message = str(info.value)
    assert "\n" not in message and str(path) in message, message
    return info.value


# --- scene_id stays inside the scenes folder ------------------------------------------------
@pytest.mark.parametrize("kind", ["dotdot", "deep_dotdot", "absolute", "inner_dotdot", "nul"])
def test_a_scene_id_outside_the_scenes_folder_is_refused_before_any_scene_is_opened(world, tmp_path, monkeypatch,
                                                                                    kind):
    root, scenes, recs = world
    scene_id = {
        "dotdot": "../outside/x.glb",
        "deep_dotdot": "../../../../../../../../etc/passwd",
        "absolute": str(root / "outside" / "x.glb"),
        "inner_dotdot": "maps/../../outside/x.glb",
        "nul": "maps/two_rooms.glb\x00.npy",
    }[kind]
    scenes_dir = tmp_path / "scenes"
    shutil.copytree(scenes, scenes_dir)
    good, bad = copy.deepcopy(recs)
    bad["episode_id"] = "e-out"
    bad["scene_id"] = scene_id
    path = write_records(tmp_path / "hostile.json.gz", [good, bad])
    opened = []

    def load_scene(p, *args, **kwargs):
        opened.append(p)
        raise AssertionError(f"load_scene({p}) was called")

    monkeypatch.setattr(loading, "load_scene", load_scene)
    err = one_error(path, scenes_dir)
    assert err.field == "scene_id" and "'e-out'" in str(err) and "scenes folder" in str(err)
    assert "accepted: a path relative to the scenes folder" in str(err)
    assert opened == []  # refused before the first (valid) episode's scene was read


def test_scene_ids_inside_the_folder_still_load(world, tmp_path):
    _, scenes, recs = world
    a, b = copy.deepcopy(recs)
    b["scene_id"] = "maps/../maps/two_rooms.glb"
    path = write_records(tmp_path / "inside.json.gz", [a, b])
    assert [e.scene_id for e in load_episodes(path, scenes)] == [ROOMS_ID, "maps/../maps/two_rooms.glb"]


def test_scene_ids_examples_run():
    result = doctest.testmod(scene_ids, raise_on_error=False)
    assert result.attempted >= 2 and result.failed == 0


def test_falcon_eval_refuses_an_escaping_scene_id_in_one_line(world, tmp_path, capsys):
    root, scenes, recs = world
    bad = copy.deepcopy(recs)
    for r in bad:
        r["scene_id"] = "../outside/x.glb"
    path = write_records(tmp_path / "escape.json.gz", bad)
    argv = ["policy=astar", f"dataset={path}", f"env.scenes_dir={scenes}", "max_episodes=2", "progress=false",
            f"out={tmp_path / 'out'}"]
    assert eval_main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("falcon-eval: error:") and "scene_id" in err[0], err
    assert not (tmp_path / "out" / "episodes.jsonl").exists()


def test_a_scenes_folder_linked_from_another_disk_loads(world, tmp_path):
    """Habitat's layout: data/scene_datasets/hm3d is often a symbolic link; the user's links are followed."""
    _, scenes, recs = world
    linked = tmp_path / "scene_datasets"
    linked.mkdir()
    (linked / "maps").symlink_to(scenes / "maps", target_is_directory=True)
    path = write_records(tmp_path / "linked.json.gz", copy.deepcopy(recs))
    assert [e.scene_id for e in load_episodes(path, linked)] == [r["scene_id"] for r in recs]


# --- every number in range ------------------------------------------------------------------
def _parent(rec, dotted: str, up: int):
    """The object holding the field ``dotted`` ("goals.0.radius"; "UP" is the height coordinate) and its key."""
    keys = [int(k) if k.isdigit() else up if k == "UP" else k for k in dotted.split(".")]
    for key in keys[:-1]:
        rec = rec[key]
    return rec, keys[-1]


CORRUPTIONS = [  # (dotted field in the record, new value or a function of the old one, field named in the error)
    ("info.geodesic_distance", math.nan, "info.geodesic_distance"),
    ("info.geodesic_distance", -1.0, "info.geodesic_distance"),
    ("info.geodesic_distance", math.inf, "info.geodesic_distance"),
    ("info.geodesic_distance", "7.0", "info.geodesic_distance"),
    ("goals.0.radius", math.nan, "goals[0].radius"),
    ("goals.0.radius", -0.2, "goals[0].radius"),
    ("goals.0.radius", 0.0, "goals[0].radius"),
    ("info.human_0_speed", 1e9, "info.human_0_speed"),
    ("info.human_0_speed", math.nan, "info.human_0_speed"),
    ("info.human_0_speed", 0.0, "info.human_0_speed"),
    ("start_position.UP", lambda z: z + 50.0, "start_position"),
    ("goals.0.position.UP", lambda z: z - 50.0, "goals[0].position"),
    ("info.human_0_waypoint_2_position.UP", lambda z: z + 2.0, "info.human_0_waypoint_2_position"),
    ("start_position.0", 10**400, "start_position"),
    ("start_position.2", math.inf, "start_position"),
    ("start_rotation.3", math.nan, "start_rotation"),
    ("start_rotation", [1.0, 1.0, 0.0, 0.0], "start_rotation"),
    ("info.human_0_waypoint_0_rotation", [0.0, 0.5, 0.0, 0.5], "info.human_0_waypoint_0_rotation"),
    ("info.human_num", -1, "info.human_num"),
    ("info.human_num", 1.5, "info.human_num"),
    ("info.human_num", True, "info.human_num"),
]


@pytest.mark.parametrize(("dotted", "value", "field"), CORRUPTIONS,
                         ids=[f"{c[0]}={'moved' if callable(c[1]) else 'a 401-digit int' if c[1] == 10**400 else c[1]}"
                              for c in CORRUPTIONS])
def test_an_impossible_value_is_refused_naming_file_episode_field_value_and_range(world, up, tmp_path, dotted, value,
                                                                                  field):
    _, scenes, recs = world
    good, bad = copy.deepcopy(recs)
    bad["episode_id"] = "e-bad"
    obj, key = _parent(bad, dotted, up)
    obj[key] = value(obj[key]) if callable(value) else value
    path = tmp_path / "bad.json.gz"
    path.write_bytes(gzip.compress(json.dumps({"episodes": [good, bad]}).encode()))  # NaN, Infinity tokens as is
    err = one_error(path, scenes)
    assert err.field == field and "'e-bad'" in str(err), str(err)
    assert "accepted" in str(err) or "expected" in str(err), str(err)


def test_the_floor_tolerance_is_the_documented_one(world, up, tmp_path):
    _, scenes, recs = world
    ok = copy.deepcopy(recs[0])
    ok["start_position"][up] += FLOOR_TOLERANCE - 0.1
    assert len(load_episodes(write_records(tmp_path / "ok.json.gz", [ok]), scenes)) == 1
    bad = copy.deepcopy(recs[0])
    bad["start_position"][up] += FLOOR_TOLERANCE + 0.1
    err = one_error(write_records(tmp_path / "bad.json.gz", [bad]), scenes)
    assert err.field == "start_position" and f"within {FLOOR_TOLERANCE} m of the floor" in str(err)


def test_loaded_values_are_finite_and_in_range(world, tmp_path):
    _, scenes, recs = world
    for e in load_episodes(write_records(tmp_path / "ok.json.gz", recs), scenes):
        assert math.isfinite(e.geodesic_distance) and e.geodesic_distance >= 0 and e.goal_radius > 0
        lo, hi = records.HUMAN_SPEED_LIMITS
        assert np.all((e.human_speeds > lo) & (e.human_speeds <= hi))
        assert np.all(np.isfinite(e.human_waypoints)) and np.all(np.isfinite(e.start))


def test_an_empty_episode_list_names_the_file(world, tmp_path):
    _, scenes, _ = world
    err = one_error(write_records(tmp_path / "empty.json.gz", []), scenes)
    assert err.field == "episodes" and "no episodes" in str(err)
    split = tmp_path / "split" / "val.json.gz"
    split.parent.mkdir()
    write_records(split, [])
    (split.parent / "content").mkdir()
    write_records(split.parent / "content" / "two_rooms.json.gz", [])
    err = one_error(split, scenes)
    assert "no episodes" in str(err) and "content" in str(err)


def test_hostile_shapes_give_one_line(world, tmp_path, monkeypatch):
    _, scenes, recs = world
    deep = tmp_path / "deep.json.gz"
    deep.write_bytes(gzip.compress(b'{"episodes": ' + b"[" * 100_000 + b"]" * 100_000 + b"}"))
    assert "RecursionError" in str(one_error(deep, scenes))
    digits = tmp_path / "digits.json.gz"
    digits.write_bytes(gzip.compress(b'{"episodes": [' + b"1" * 5000 + b"]}"))
    assert "gzip JSON" in str(one_error(digits, scenes))
    latin = tmp_path / "latin.json.gz"
    latin.write_bytes(gzip.compress(b'{"episodes": ["\xff\xfe"]}'))
    assert "gzip JSON" in str(one_error(latin, scenes))
    cut = tmp_path / "cut.json.gz"
    cut.write_bytes(write_records(tmp_path / "whole.json.gz", recs).read_bytes()[:-20])
    assert "gzip JSON" in str(one_error(cut, scenes))
    huge = copy.deepcopy(recs[0])
    huge["scene_id"] = ["x" * 10_000] * 10_000  # a long value is quoted short
    err = one_error(write_records(tmp_path / "huge.json.gz", [huge]), scenes)
    assert err.field == "scene_id" and len(str(err)) < 500


def test_a_gzip_bomb_is_cut_at_the_size_limit(world, tmp_path, monkeypatch):
    _, scenes, _ = world
    monkeypatch.setattr(records, "MAX_EPISODE_FILE_BYTES", 2**20)
    member = gzip.compress(b" " * 2**20)  # 1 MiB of spaces in ~1 kB; two members decompress to 2 MiB
    bomb = tmp_path / "bomb.json.gz"
    bomb.write_bytes(member * 2)
    err = one_error(bomb, scenes)
    assert "more than 1 MiB" in str(err) and "MAX_EPISODE_FILE_BYTES" in str(err)


def test_falcon_eval_refuses_a_nan_geodesic_and_writes_no_results(world, tmp_path, capsys):
    _, scenes, recs = world
    bad = copy.deepcopy(recs)
    bad[1]["info"]["geodesic_distance"] = math.nan
    path = tmp_path / "nan.json.gz"
    path.write_bytes(gzip.compress(json.dumps({"episodes": bad}).encode()))
    argv = ["policy=astar", f"dataset={path}", f"env.scenes_dir={scenes}", "max_episodes=2", "progress=false",
            f"out={tmp_path / 'out'}"]
    assert eval_main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "info.geodesic_distance" in err[0] and "nan" in err[0], err
    assert not (tmp_path / "out" / "episodes.jsonl").exists()


def test_the_sampler_never_writes_speeds_the_loader_refuses():
    top = records.HUMAN_SPEED_LIMITS[1]
    EpisodeSamplerConfig(robot_speed=top / 1.2)
    with pytest.raises(FalconInputError, match="robot_speed"):
        EpisodeSamplerConfig(robot_speed=top)


def test_a_fifo_or_a_folder_is_refused_without_reading(world, tmp_path):
    _, scenes, _ = world
    fifo = tmp_path / "pipe.json.gz"
    os.mkfifo(fifo)  # reading it would block until a writer came
    assert "not a regular file" in str(one_error(fifo, scenes))
    folder = tmp_path / "folder.json.gz"
    folder.mkdir()
    assert "not a regular file" in str(one_error(folder, scenes))

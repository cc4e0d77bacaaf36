"""Built-in datasets generated on demand and cached; the ``falcon-data episodes`` CLI."""

from __future__ import annotations

import gzip
import json

import numpy as np
import pytest

from falcon.cli.data import main as data_main
from falcon.sim.episodes.datasets import BUILTIN, CASTLE_SCENE_ID, data_root, load_dataset, scenes_dir, split_dir
from falcon.sim.episodes.episodes import load_episodes
from falcon.errors import FalconInputError

TINY = dict(num_scenes=2, episodes_per_scene=3)


@pytest.fixture(scope="module")
def home_val(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    return root, load_dataset("social-proc-home", "val", root=root, **TINY)


def test_builds_a_split_with_both_families(home_val):
    root, (paths, episodes) = home_val
    scenes_dir = root / "social-proc-home" / "scenes"
    assert [p.relative_to(scenes_dir).parts[0] for p in paths] == ["home", "office"]
    assert all(p.is_file() for p in paths)
    assert len(episodes) == 6 and len({e.episode_id for e in episodes}) == 6
    ids = {p.relative_to(scenes_dir).as_posix() for p in paths}
    assert {e.scene_id for e in episodes} == ids
    assert all(e.human_num >= 1 for e in episodes)
    manifest = json.loads((split_dir("social-proc-home", "val", root, **TINY) / "manifest.json").read_text())
    assert manifest["versions"]["datasets"] >= 1 and manifest["episodes_per_scene"] == 3


def test_cache_is_reused_and_rebuilt_when_the_request_changes(home_val):
    root, (_, episodes) = home_val
    ep_file = split_dir("social-proc-home", "val", root, **TINY) / "val.json.gz"
    stamp = ep_file.stat().st_mtime_ns
    _, again = load_dataset("social-proc-home", "val", root=root, **TINY)
    assert ep_file.stat().st_mtime_ns == stamp  # not rewritten
    assert [e.episode_id for e in again] == [e.episode_id for e in episodes]
    np.testing.assert_array_equal(again[0].start, episodes[0].start)
    # Another seed is another dataset: built in its own folder, different episodes; the first stays.
    _, other = load_dataset("social-proc-home", "val", root=root, seed=1, **TINY)
    assert split_dir("social-proc-home", "val", root, seed=1, **TINY) != ep_file.parent
    assert ep_file.stat().st_mtime_ns == stamp
    assert {e.scene_id for e in other}.isdisjoint({e.scene_id for e in episodes})
    # Back to the first request: reused as it was.
    _, back = load_dataset("social-proc-home", "val", root=root, **TINY)
    assert ep_file.stat().st_mtime_ns == stamp
    np.testing.assert_array_equal(back[-1].goal, episodes[-1].goal)
    # A changed manifest (another generator version) is rebuilt in place.
    manifest = ep_file.parent / "manifest.json"
    manifest.write_text(manifest.read_text().replace('"episodes_per_scene": 3', '"episodes_per_scene": 99'))
    load_dataset("social-proc-home", "val", root=root, **TINY)
    assert ep_file.stat().st_mtime_ns != stamp


def test_caller_gets_scenes_and_grids_by_scene_id(home_val):
    root, (paths, _) = home_val
    scene_cache, grid_cache = {}, {}
    got, episodes = load_dataset("social-proc-home", "val", root=root, scenes=scene_cache, navgrids=grid_cache, **TINY)
    ids = [p.relative_to(scenes_dir("social-proc-home", root)).as_posix() for p in got]
    assert got == paths and sorted(scene_cache) == sorted(grid_cache) == sorted(ids)
    assert all(grid_cache[e.scene_id].is_navigable(e.start) for e in episodes)


def test_same_seed_same_bytes_anywhere(home_val, tmp_path):
    root, _ = home_val
    load_dataset("social-proc-home", "val", root=tmp_path, **TINY)
    a = (split_dir("social-proc-home", "val", root, **TINY) / "val.json.gz").read_bytes()
    b = (split_dir("social-proc-home", "val", tmp_path, **TINY) / "val.json.gz").read_bytes()
    assert a == b


def test_splits_use_disjoint_scenes(tmp_path):
    train, _ = load_dataset("social-proc-home", "train", root=tmp_path, num_scenes=1, episodes_per_scene=1)
    test, _ = load_dataset("social-proc-home", "test", root=tmp_path, num_scenes=1, episodes_per_scene=1)
    assert set(train).isdisjoint(test)


def test_data_dir_from_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("FALCON_DATA_DIR", str(tmp_path / "env-root"))
    assert data_root() == tmp_path / "env-root"
    assert data_root(tmp_path / "given") == tmp_path / "given"
    monkeypatch.delenv("FALCON_DATA_DIR")
    assert data_root().name == "falcon-socialnav"


def test_hall_test_split_has_the_castle(shared_scenes, tmp_path):
    castle_map = shared_scenes / "skokloster-castle_topdown_islands.npy"
    paths, episodes = load_dataset("social-proc-hall", "test", root=tmp_path, num_scenes=0, episodes_per_scene=2,
                                   castle_map=str(castle_map))
    assert [p.relative_to(tmp_path / "social-proc-hall" / "scenes").as_posix() for p in paths] == [CASTLE_SCENE_ID]
    assert len(episodes) == 2 and all(e.scene_id == CASTLE_SCENE_ID for e in episodes)
    assert all(e.geodesic_distance >= 6.0 for e in episodes)  # the hall split samples 6-24 m episodes


@pytest.mark.parametrize(("args", "kwargs", "match"), [
    (("social-hm3d", "train"), {}, "known: social-proc-home, social-proc-hall"),
    (("social-proc-hall", "train"), {}, "has no 'train' split; it has: test"),
    (("social-proc-home", "val"), dict(num_scenes=0), "empty"),
    (("social-proc-home", "val"), dict(episodes_per_scene=0), "empty"),
    (("social-proc-home", "val"), dict(num_scene=3), "unknown dataset option 'num_scene'"),
    (("social-proc-home", "val"), dict(seed=-1), "seed"),
    (("social-proc-home", "val"), dict(sampler={"min_geodesc": 1.0}), "sampler.min_geodesc"),
    (("social-proc-hall", "test"), dict(castle_map="/nowhere/castle.npy"), "castle_map"),
])
def test_bad_requests_raise_one_clear_error(tmp_path, args, kwargs, match):
    with pytest.raises(FalconInputError, match=match):
        load_dataset(*args, root=tmp_path, **kwargs)
    assert not list((tmp_path / args[0]).glob(f"{args[1]}*/manifest.json"))


def test_every_builtin_split_is_declared():
    assert set(BUILTIN["social-proc-home"]) == {"train", "val", "test"}
    assert set(BUILTIN["social-proc-hall"]) == {"test"}


def test_cli_writes_a_dataset_for_a_folder_of_scenes(home_val, shared_scenes, tmp_path, capsys):
    root, (paths, _) = home_val
    scenes = tmp_path / "scenes"  # home/ and office/ sub-folders of .glb
    for p in paths:
        (scenes / p.parent.name).mkdir(parents=True)
        (scenes / p.parent.name / p.name).write_bytes(p.read_bytes())
    out = tmp_path / "eps" / "val.json.gz"
    argv = ["episodes", "--scenes", str(scenes), "--out", str(out), "--num", "2", "--seed", "5", "--split", "val"]
    assert data_main(argv) == 0
    assert "wrote 4 episodes (2 scenes" in capsys.readouterr().out
    first = out.read_bytes()
    episodes = load_episodes(out, scenes)
    assert sorted({e.scene_id for e in episodes}) == ["home/home_10000.glb", "office/office_10001.glb"]
    assert data_main(argv) == 0 and out.read_bytes() == first
    assert data_main(argv[:-2] + ["--split", "test"]) == 0 and out.read_bytes() != first
    # Habitat's content/ layout reads back the same episodes.
    assert data_main(argv + ["--content"]) == 0
    assert json.loads(gzip.decompress(out.read_bytes())) == {"episodes": []}
    assert [e.episode_id for e in load_episodes(out, scenes)] == [e.episode_id for e in episodes]


def test_cli_on_a_real_scene(shared_scenes, tmp_path):
    (tmp_path / "scenes").mkdir()
    (tmp_path / "scenes" / "simple_room.glb").write_bytes((shared_scenes / "simple_room.glb").read_bytes())
    out = tmp_path / "room.json.gz"
    assert data_main(["episodes", "--scenes", str(tmp_path / "scenes"), "--out", str(out), "--num", "3"]) == 0
    episodes = load_episodes(out, tmp_path / "scenes")
    assert len(episodes) == 3 and all(e.scene_id == "simple_room.glb" for e in episodes)


def test_cli_bad_input_exits_2(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert data_main(["episodes", "--scenes", str(tmp_path / "empty"), "--out", str(tmp_path / "x.json.gz"),
                      "--num", "1"]) == 2
    assert "no scene files" in capsys.readouterr().err
    assert data_main(["episodes", "--scenes", str(tmp_path), "--out", str(tmp_path / "x.json"), "--num", "1"]) == 2
    assert ".json.gz" in capsys.readouterr().err

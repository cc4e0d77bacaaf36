"""Episode generation (SPEC §10), the Habitat PointNav-v1 file format and the validating loader."""

from __future__ import annotations

import gzip
import json
import math

import numpy as np
import pytest

from falcon.sim.episodes.episode_sampler import EpisodeSamplerConfig, sample_episodes
from falcon.sim.episodes.episodes import (
    Episode,
    default_human_speeds,
    load_episodes,
    quaternion_to_yaw,
    save_episodes,
    yaw_to_quaternion,
)
from falcon.sim.navigation.navgrid import build_navgrid
from falcon.sim.crowd.population import DEFAULT_BINS
from falcon.sim.scenes.procedural import export_scene, generate_scene
from falcon.sim.scenes.loading import load_scene
from falcon.sim.scenes.topdown import scene_from_topdown
from falcon.errors import FalconInputError

HOME_ID = "home/home_00000.glb"
ROOMS_ID = "maps/two_rooms.glb"


@pytest.fixture(scope="module")
def scenes_dir(tmp_path_factory):
    """A procedural home and a two-island map (two 3.9 m rooms split by a wall), exported as .glb."""
    root = tmp_path_factory.mktemp("scenes")
    export_scene(generate_scene("home", 0), root / "home")
    grid = np.full((42, 82), -1, dtype=np.int32)
    grid[1:-1, 1:40] = 0
    grid[1:-1, 42:-1] = 0
    export_scene(scene_from_topdown(grid, cell=0.1, name="two_rooms"), root / "maps")
    return root


@pytest.fixture(scope="module")
def loaded(scenes_dir):
    scenes = {sid: load_scene(scenes_dir / sid) for sid in (HOME_ID, ROOMS_ID)}
    grids = {sid: build_navgrid(s) for sid, s in scenes.items()}
    return scenes, grids


@pytest.fixture(scope="module")
def home_episodes(loaded):
    _, grids = loaded
    return sample_episodes(grids[HOME_ID], HOME_ID, 30, np.random.default_rng(7))


def test_generated_episodes_follow_the_spec(loaded, home_episodes):
    _, grids = loaded
    grid = grids[HOME_ID]
    cfg = EpisodeSamplerConfig()
    ratios = []
    for e in home_episodes:
        island = grid.island_of(e.start)
        assert island > 0 and grid.island_of(e.goal) == island
        field = grid.geodesic_field(e.goal)
        geo = float(grid.geodesic_distance(field, e.start))
        assert cfg.min_geodesic - 0.1 <= geo <= cfg.max_geodesic + 0.1
        assert e.geodesic_distance == pytest.approx(geo, abs=0.1)  # symmetric up to the cell
        ratios.append(e.geodesic_distance / np.linalg.norm(e.goal - e.start))
        assert -math.pi <= e.start_yaw < math.pi
        lo, hi = DEFAULT_BINS.count_range(grid.island_areas[island])
        assert lo <= e.human_num <= hi
        assert e.human_waypoints.shape == (e.human_num, 3, 2)
        assert np.all(grid.island_of(e.human_waypoints) == island)
        cells = grid.world_to_cell(e.human_waypoints)
        assert np.all(grid.clearance[cells[..., 0], cells[..., 1]] >= cfg.human_clearance - 1e-9)
        assert np.all(np.linalg.norm(e.human_waypoints[:, 0] - e.start, axis=-1) >= cfg.human_start_gap)
        assert np.all(np.linalg.norm(np.diff(e.human_waypoints, axis=1), axis=-1) >= cfg.human_leg)
        assert np.all((0.8 <= e.human_speeds) & (e.human_speeds <= 1.2))
        assert e.floor_z == grid.floor_z
    assert np.mean(np.array(ratios) >= cfg.hard_ratio) >= cfg.hard_share
    assert len({e.episode_id for e in home_episodes}) == len(home_episodes)
    assert np.std([e.start_yaw for e in home_episodes]) > 1.0  # yaws spread over the circle


def test_generated_episodes_record_each_humans_attention(loaded, home_episodes, tmp_path):
    """The sampler writes the attention env.distracted_fraction reads: the value a file without it derives."""
    from falcon.sim.episodes.episodes import default_human_attention

    scenes, _ = loaded
    for ep in home_episodes:
        np.testing.assert_array_equal(ep.human_attention, default_human_attention(ep.episode_id, ep.human_num))
    path = save_episodes(tmp_path / "eps.json.gz", home_episodes[:3], scenes)
    info = json.loads(gzip.decompress(path.read_bytes()))["episodes"][0]["info"]
    assert [k for k in info if k.endswith("_attention")] == [f"human_{i}_attention" for i in range(home_episodes[0].human_num)]


def test_generation_is_seeded(loaded, tmp_path):
    scenes, grids = loaded
    files = []
    for k, seed in enumerate((3, 3, 4)):
        eps = sample_episodes(grids[HOME_ID], HOME_ID, 5, np.random.default_rng(seed))
        files.append(save_episodes(tmp_path / f"e{k}.json.gz", eps, scenes).read_bytes())
    assert files[0] == files[1]
    assert files[0] != files[2]


def test_custom_range_and_share(loaded):
    _, grids = loaded
    cfg = EpisodeSamplerConfig(min_geodesic=1.0, max_geodesic=2.0, hard_share=0.0)
    eps = sample_episodes(grids[ROOMS_ID], ROOMS_ID, 10, np.random.default_rng(0), cfg, id_start=100)
    assert [e.episode_id for e in eps] == [str(100 + k) for k in range(10)]
    assert all(1.0 <= e.geodesic_distance <= 2.0 for e in eps)
    # Both islands are used; an episode never crosses the wall.
    islands = {int(grids[ROOMS_ID].island_of(e.start)) for e in eps}
    assert all(grids[ROOMS_ID].island_of(e.goal) == grids[ROOMS_ID].island_of(e.start) for e in eps)
    assert len(islands) == 2


def test_impossible_range_raises_naming_the_scene(loaded):
    _, grids = loaded
    cfg = EpisodeSamplerConfig(min_geodesic=30.0, max_geodesic=40.0, attempts=5)
    with pytest.raises(FalconInputError, match="two_rooms.*min_geodesic"):
        sample_episodes(grids[ROOMS_ID], ROOMS_ID, 1, np.random.default_rng(0), cfg)


@pytest.mark.parametrize(("kwargs", "field"), [
    (dict(min_geodesic=5.0, max_geodesic=4.0), "min_geodesic"),
    (dict(hard_share=1.5), "hard_share"),
    (dict(hard_ratio=0.9), "hard_ratio"),
    (dict(human_clearance=-1.0), "human_clearance"),
])
def test_sampler_config_validated(kwargs, field):
    with pytest.raises(FalconInputError, match=field):
        EpisodeSamplerConfig(**kwargs)


def test_round_trip_and_habitat_shape(loaded, home_episodes, scenes_dir, tmp_path):
    scenes, _ = loaded
    path = save_episodes(tmp_path / "val.json.gz", home_episodes, scenes)
    data = json.loads(gzip.decompress(path.read_bytes()))
    rec = data["episodes"][0]
    assert set(rec) == {"episode_id", "scene_id", "start_position", "start_rotation", "goals", "info"}
    assert rec["scene_id"] == HOME_ID and isinstance(rec["episode_id"], str)
    assert len(rec["start_position"]) == 3 and len(rec["start_rotation"]) == 4
    assert set(rec["goals"][0]) == {"position", "radius"}
    n = rec["info"]["human_num"]
    for i in range(n):
        for w in range(3):
            assert len(rec["info"][f"human_{i}_waypoint_{w}_position"]) == 3
        assert len(rec["info"][f"human_{i}_waypoint_0_rotation"]) == 4
    # The procedural .glb is y-up: heights go in the file's y, the floor plane is x/z.
    assert rec["start_position"][1] == pytest.approx(home_episodes[0].floor_z)
    back = load_episodes(path, scenes_dir)
    assert len(back) == len(home_episodes)
    for a, b in zip(home_episodes, back):
        assert (a.episode_id, a.scene_id) == (b.episode_id, b.scene_id)
        np.testing.assert_allclose(b.start, a.start, atol=1e-9)
        np.testing.assert_allclose(b.goal, a.goal, atol=1e-9)
        assert math.remainder(b.start_yaw - a.start_yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
        np.testing.assert_allclose(b.human_waypoints, a.human_waypoints, atol=1e-9)
        np.testing.assert_allclose(np.remainder(b.human_start_yaw - a.human_start_yaw + 1, 2 * np.pi), 1.0, atol=1e-9)
        np.testing.assert_array_equal(b.human_speeds, a.human_speeds)
        assert b.geodesic_distance == a.geodesic_distance


def test_quaternion_convention_is_habitats(loaded, shared_scenes):
    # Habitat: the agent looks along -z of its y-up world; a yaw turn is about +y.
    scenes, _ = loaded
    to_project = scenes[HOME_ID].to_project
    for yaw in np.linspace(-3.0, 3.0, 7):
        q = np.array(yaw_to_quaternion(yaw, to_project))
        assert q[0] == 0 and q[2] == 0 and np.linalg.norm(q) == pytest.approx(1.0)
        x, y, z, w = q
        # Rotate Habitat's forward (0, 0, -1) by q, then map it to the project frame.
        rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        heading = to_project[:3, :3] @ rot @ [0.0, 0.0, -1.0]
        np.testing.assert_allclose(heading, [math.cos(yaw), math.sin(yaw), 0.0], atol=1e-12)
        assert quaternion_to_yaw(q, to_project) == pytest.approx(yaw)
    # A z-up scene (the shared simple_room): the turn is about the file's z.
    z_up = load_scene(shared_scenes / "simple_room.glb").to_project
    q = yaw_to_quaternion(0.3, z_up)
    assert q[0] == 0 and q[1] == 0 and quaternion_to_yaw(q, z_up) == pytest.approx(0.3)


def test_content_files_are_read(loaded, home_episodes, scenes_dir, tmp_path):
    scenes, _ = loaded
    path = save_episodes(tmp_path / "train" / "train.json.gz", home_episodes, scenes, content=True)
    assert json.loads(gzip.decompress(path.read_bytes())) == {"episodes": []}
    assert (tmp_path / "train" / "content" / "home_00000.json.gz").is_file()
    back = load_episodes(path, scenes_dir)
    assert [e.episode_id for e in back] == [e.episode_id for e in home_episodes]


def write_records(path, records):
    path.write_bytes(gzip.compress(json.dumps({"episodes": records}).encode()))
    return path


def good_record(loaded, home_episodes):
    from falcon.sim.episodes.episodes import episode_to_json

    scenes, _ = loaded
    ep = next(e for e in home_episodes if e.human_num >= 1)
    return episode_to_json(ep, scenes[HOME_ID])


def test_authors_files_without_speeds_get_seeded_speeds(loaded, home_episodes, scenes_dir, tmp_path):
    rec = good_record(loaded, home_episodes)
    n = rec["info"]["human_num"]
    for i in range(n):
        del rec["info"][f"human_{i}_speed"]
    path = write_records(tmp_path / "a.json.gz", [rec])
    a = load_episodes(path, scenes_dir)[0].human_speeds
    b = load_episodes(path, scenes_dir)[0].human_speeds
    c = load_episodes(path, scenes_dir, speed_seed=1)[0].human_speeds
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, default_human_speeds(rec["episode_id"], n, 0))
    assert not np.array_equal(a, c)
    assert np.all((0.8 <= a) & (a <= 1.2))


def corrupt(rec, how):
    rec = json.loads(json.dumps(rec))
    info = rec["info"]
    if how == "missing_scene":
        rec["scene_id"] = "home/nowhere.glb"
    elif how == "bad_type":
        rec["start_position"] = "abc"
    elif how == "short_vector":
        rec["goals"][0]["position"] = [1.0, 2.0]
    elif how == "missing_goals":
        del rec["goals"]
    elif how == "missing_waypoint":
        del info["human_0_waypoint_2_position"]
    elif how == "bad_quaternion":
        rec["start_rotation"] = [0.0, 0.0, 0.0, 0.0]
    elif how == "bad_human_num":
        info["human_num"] = "two"
    elif how == "start_off_grid":
        rec["start_position"] = [500.0, 0.0, 500.0]
    elif how == "goal_off_island":
        rec["goals"][0]["position"] = [-50.0, 0.0, 3.0]
    elif how == "human_off_island":
        info["human_0_waypoint_1_position"] = [500.0, 0.0, 500.0]
    elif how == "bad_speed":
        info["human_0_speed"] = -1.0
    return rec


@pytest.mark.parametrize(("how", "field"), [
    ("missing_scene", "scene_id"),
    ("bad_type", "start_position"),
    ("short_vector", "goals[0].position"),
    ("missing_goals", "goals"),
    ("missing_waypoint", "info.human_0_waypoint_2_position"),
    ("bad_quaternion", "start_rotation"),
    ("bad_human_num", "info.human_num"),
    ("start_off_grid", "start_position"),
    ("goal_off_island", "goals[0].position"),
    ("human_off_island", "info.human_0_waypoint_1_position"),
    ("bad_speed", "info.human_0_speed"),
])
def test_loader_names_file_episode_and_field(loaded, home_episodes, scenes_dir, tmp_path, how, field):
    good = good_record(loaded, home_episodes)
    bad = corrupt(good, how)
    bad["episode_id"] = "e-bad"
    path = write_records(tmp_path / "bad.json.gz", [good, bad])
    with pytest.raises(FalconInputError) as err:
        load_episodes(path, scenes_dir)
    msg = str(err.value)
    assert str(path) in msg and "'e-bad'" in msg and f"field '{field}'" in msg
    assert err.value.field == field


def test_goal_on_the_other_island_is_rejected(loaded, scenes_dir, tmp_path):
    scenes, grids = loaded
    grid = grids[ROOMS_ID]
    rng = np.random.default_rng(0)
    left = grid.sample_navigable(rng, 1, island=1)[0]
    right = grid.sample_navigable(rng, 1, island=2)[0]
    ep = Episode("x", ROOMS_ID, left, 0.0, right, 5.0, floor_z=grid.floor_z)
    path = save_episodes(tmp_path / "islands.json.gz", [ep], scenes)
    with pytest.raises(FalconInputError, match="goals\\[0\\].position.*island"):
        load_episodes(path, scenes_dir)


def test_file_level_errors(scenes_dir, tmp_path, loaded, home_episodes):
    with pytest.raises(FalconInputError, match="not found"):
        load_episodes(tmp_path / "none.json.gz", scenes_dir)
    (tmp_path / "plain.json.gz").write_text("not gzip")
    with pytest.raises(FalconInputError, match="gzip JSON"):
        load_episodes(tmp_path / "plain.json.gz", scenes_dir)
    (tmp_path / "list.json.gz").write_bytes(gzip.compress(b"[1, 2]"))
    with pytest.raises(FalconInputError, match="episodes"):
        load_episodes(tmp_path / "list.json.gz", scenes_dir)
    rec = good_record(loaded, home_episodes)
    path = write_records(tmp_path / "dup.json.gz", [rec, rec])
    with pytest.raises(FalconInputError, match="duplicate"):
        load_episodes(path, scenes_dir)


def test_loader_fills_the_caller_caches(loaded, home_episodes, scenes_dir, tmp_path):
    scenes, _ = loaded
    path = save_episodes(tmp_path / "c.json.gz", home_episodes[:3], scenes)
    scene_cache, grid_cache = {}, {}
    load_episodes(path, scenes_dir, scenes=scene_cache, navgrids=grid_cache)
    assert set(scene_cache) == set(grid_cache) == {HOME_ID}

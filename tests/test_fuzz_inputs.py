"""Fuzzing the input files: a corrupted episode file or scene either loads or fails in one line, nothing else.

Random corruptions of valid files (bytes flipped, files cut short, JSON values
swapped for other types, NaN, infinities or huge numbers, keys dropped) go
through the episode loader and ``falcon-data scene-info`` in-process. Each must
either succeed (and then every loaded number is finite and in range) or raise
:class:`FalconInputError` / exit 2 with one line on stderr: never another
exception, never a hang (hypothesis' deadline bounds every example).
"""

from __future__ import annotations

import base64
import contextlib
import copy
import gzip
import io
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from episode_files import ROOMS_ID, loaded_scene, make_scenes_dir, valid_records
from falcon.cli.data import build_parser, main as data_main
from falcon.errors import FalconInputError
from falcon.sim.episodes.episodes import FLOOR_TOLERANCE, load_episodes
from falcon.sim.episodes.records import HUMAN_SPEED_LIMITS

# Fixed examples (derandomize, no database): the same cases in every CI run, well under a minute in all.
FUZZ = settings(max_examples=60, deadline=5000, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """``(folder, scenes_dir, valid records, scene, navgrid)``; the loader's caches are filled from the last two."""
    folder = tmp_path_factory.mktemp("fuzz")
    scenes_dir = make_scenes_dir(folder / "scenes")
    scene, grid = loaded_scene(scenes_dir)
    return folder, scenes_dir, valid_records(scenes_dir), scene, grid


def load_or_refuse(world, data: bytes) -> None:
    """Write ``data`` as an episode file and load it: it loads in range, or raises one FalconInputError line."""
    folder, scenes_dir, _, scene, grid = world
    path = folder / "fuzzed.json.gz"
    path.write_bytes(data)
    try:  # the caches hold the scene: a scene_id left intact costs no scene load
        episodes = load_episodes(path, scenes_dir, scenes={ROOMS_ID: scene}, navgrids={ROOMS_ID: grid})
    except FalconInputError as err:
        message = str(err)
        assert "\n" not in message and str(path) in message and len(message) < 1000, message
        return
    for e in episodes:
        assert math.isfinite(e.geodesic_distance) and e.geodesic_distance >= 0
        assert math.isfinite(e.goal_radius) and e.goal_radius > 0
        assert math.isfinite(e.start_yaw) and np.all(np.isfinite(e.human_start_yaw))
        assert np.all(np.isfinite(e.start)) and np.all(np.isfinite(e.goal)) and np.all(np.isfinite(e.human_waypoints))
        assert abs(e.floor_z - grid.floor_z) <= FLOOR_TOLERANCE
        assert np.all((e.human_speeds > HUMAN_SPEED_LIMITS[0]) & (e.human_speeds <= HUMAN_SPEED_LIMITS[1]))
        assert e.human_waypoints.shape == (e.human_num, 3, 2) and len(e.human_speeds) == e.human_num


def _paths(obj, prefix=()):
    """Every (key path) inside a JSON value, containers included."""
    yield prefix
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ()
    for key, value in items:
        yield from _paths(value, prefix + (key,))


HOSTILE_VALUES = st.one_of(
    st.none(), st.booleans(), st.text(max_size=8),
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 1e-320, 0, -1, 10**400, -(10**30), 2**63]),
    st.floats(allow_nan=True, allow_infinity=True), st.integers(),
    st.lists(st.floats(allow_nan=True), max_size=5), st.just([[[[[]]]]]), st.just({}), st.just({"a": [1, 2]}),
)


@st.composite
def corrupted_records(draw, records):
    """The valid records with 1-4 fields replaced by hostile values or dropped."""
    doc = {"episodes": copy.deepcopy(records)}
    for _ in range(draw(st.integers(1, 4))):
        paths = [p for p in _paths(doc) if len(p) >= 2]
        where = draw(st.sampled_from(paths))
        parent = doc
        for key in where[:-1]:
            parent = parent[key]
        if draw(st.booleans()) and isinstance(parent, dict):
            del parent[where[-1]]
        else:
            parent[where[-1]] = copy.deepcopy(draw(HOSTILE_VALUES))  # st.just gives one shared object
    return doc


def test_the_loader_loads_or_refuses_swapped_and_dropped_values(world):
    records = world[2]

    @FUZZ
    @given(corrupted_records(records))
    def check(doc):
        load_or_refuse(world, gzip.compress(json.dumps(doc).encode()))  # NaN / Infinity written as such tokens

    check()


def test_the_loader_loads_or_refuses_flipped_and_cut_bytes(world):
    text = json.dumps({"episodes": world[2]}).encode()
    packed = gzip.compress(text)

    @FUZZ
    @given(st.booleans(), st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 255)), max_size=8),
           st.floats(0, 1))
    def check(in_gzip, flips, keep):
        data = bytearray(packed if in_gzip else text)
        for where, byte in flips:
            data[int(where * len(data))] = byte
        data = bytes(data[: max(1, int(keep * len(data)))]) if keep < 0.9 else bytes(data)
        load_or_refuse(world, data if in_gzip else gzip.compress(data))

    check()


def scene_info_or_one_line(path, *args) -> int:
    """``falcon-data scene-info PATH --json``: exit 0 with a JSON report, or exit 2 with one line on stderr."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = data_main(["scene-info", str(path), "--json", "--cell", "0.25", *args])
    lines = err.getvalue().strip().splitlines()
    if code == 0:
        report = json.loads(out.getvalue())
        assert report["triangles"] > 0 and report["free_area_m2"] >= report["navigable_area_m2"] >= 0
    else:
        assert code == 2 and len(lines) == 1 and lines[0].startswith("falcon-data scene-info: error:"), lines
    return code


@pytest.mark.parametrize("name", ["stage_floor1.glb", "chair.glb", "skokloster-castle_topdown_islands.npy"])
def test_scene_info_reports_or_refuses_corrupted_scene_files(shared_scenes, tmp_path_factory, name):
    original = (shared_scenes / name).read_bytes()
    folder = tmp_path_factory.mktemp("fuzz-scenes")
    path = folder / name
    header = 128 if name.endswith(".npy") else 2048  # where the lengths, shapes and the glTF JSON live
    build_parser()  # its first call imports the render subcommand's torchrl (seconds): not inside the deadline

    @settings(max_examples=25, deadline=10_000, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow])
    @given(st.lists(st.tuples(st.integers(0, 10**9), st.integers(0, 255), st.booleans()), min_size=1, max_size=6),
           st.floats(0, 1))
    def check(flips, keep):
        data = bytearray(original)
        for where, byte, near_start in flips:  # half the flips hit the header, where they do most harm
            data[where % (header if near_start else len(data))] = byte
        path.write_bytes(bytes(data[: max(1, int(keep * len(data)))]) if keep < 0.8 else bytes(data))
        scene_info_or_one_line(path)

    check()


def test_scene_info_refuses_a_npy_map_claiming_a_huge_shape(shared_scenes, tmp_path):
    data = (shared_scenes / "skokloster-castle_topdown_islands.npy").read_bytes()
    header_end = data.index(b"\n") + 1
    header = data[:header_end].decode("latin1")
    start = header.index("'shape': (") + len("'shape': (")
    claimed = header[:start] + "80000, 80000" + header[header.index(")", start):]
    claimed = claimed[:-1].ljust(header_end - 1) + "\n"  # the header keeps its length
    path = tmp_path / "huge.npy"
    path.write_bytes(claimed.encode("latin1") + data[header_end:])
    assert scene_info_or_one_line(path) == 2


# --- what the fuzzing found, kept as fixed cases -----------------------------------------------
def gltf_with_face_index(index: int) -> str:
    """A one-triangle glTF (embedded buffer) whose third face index is ``index``."""
    data = (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], dtype="<f4").tobytes()
            + np.array([0, 1, index], dtype="<u4").tobytes())
    return json.dumps({
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "buffers": [{"byteLength": len(data),
                     "uri": "data:application/octet-stream;base64," + base64.b64encode(data).decode()}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 36},
                        {"buffer": 0, "byteOffset": 36, "byteLength": 12}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                       "min": [0, 0, 0], "max": [1, 1, 0]},
                      {"bufferView": 1, "componentType": 5125, "count": 3, "type": "SCALAR"}],
    })


def test_scene_info_refuses_a_mesh_whose_faces_index_missing_vertices(tmp_path):
    (tmp_path / "ok.gltf").write_text(gltf_with_face_index(2))
    (tmp_path / "bad.gltf").write_text(gltf_with_face_index(99))  # trimesh loads it; the first use fails
    assert scene_info_or_one_line(tmp_path / "ok.gltf") == 2  # it loads: one triangle is no floor
    assert scene_info_or_one_line(tmp_path / "bad.gltf") == 2


def test_scene_info_refuses_a_npy_map_with_an_unparsable_header(tmp_path):
    path = tmp_path / "map.npy"
    np.save(path, np.zeros((8, 8), dtype=np.int32))
    data = bytearray(path.read_bytes())
    data[data.index(b"(8, 8)") + 5] = ord("(")  # numpy's header tokenizer raises its own TokenError
    path.write_bytes(bytes(data))
    assert scene_info_or_one_line(path) == 2

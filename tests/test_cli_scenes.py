"""``falcon-data scenes`` and ``falcon-data scene-info``: outputs, JSON report, PNG, exit code 2 on bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from falcon.cli.data import main
from falcon.sim.scenes.procedural import generate_scene, scene_glb_bytes


def test_scenes_generates_deterministic_files(tmp_path, capsys):
    out = tmp_path / "scenes"
    assert main(["scenes", "--family", "hall", "--num", "2", "--seed", "3", "--out", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["hall_00003.glb", "hall_00003.json", "hall_00003.stage_config.json",
                     "hall_00004.glb", "hall_00004.json", "hall_00004.stage_config.json"]
    assert (out / "hall_00004.glb").read_bytes() == scene_glb_bytes(generate_scene("hall", 4))
    assert json.loads((out / "hall_00003.json").read_text())["seed"] == 3
    assert "wrote 2 hall scenes" in capsys.readouterr().out


def info_json(args: list[str], capsys) -> dict:
    assert main(["scene-info", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_scene_info_json_for_the_shared_scenes(shared_scenes, capsys):
    room = info_json([str(shared_scenes / "simple_room.glb")], capsys)
    for key in ("triangles", "bounds", "free_area_m2", "navigable_area_m2", "islands_m2", "floor_z", "num_islands"):
        assert key in room
    assert room["triangles"] == 84
    assert np.asarray(room["bounds"]).shape == (2, 3)
    assert 0 < room["navigable_area_m2"] < room["free_area_m2"] < 10.6 * 10.9
    assert room["islands_m2"] == sorted(room["islands_m2"], reverse=True)
    assert sum(room["islands_m2"]) == pytest.approx(room["navigable_area_m2"])

    floor = info_json([str(shared_scenes / "stage_floor1.glb"), "--up", "y", "--cell", "0.1"], capsys)
    assert floor["cell"] == 0.1 and floor["bounds"][1][0] == pytest.approx(10.0, abs=0.01)
    assert floor["free_area_m2"] > 0.6 * 20 * 20

    castle = info_json([str(shared_scenes / "skokloster-castle_topdown_islands.npy")], capsys)
    assert castle["free_area_m2"] == pytest.approx(224.97, rel=0.05)
    assert castle["num_islands"] == len(castle["islands_m2"]) >= 1


def test_scene_info_text_and_png(shared_scenes, tmp_path, capsys):
    png = tmp_path / "room.png"
    assert main(["scene-info", str(shared_scenes / "simple_room.glb"), "--cell", "0.1", "--png", str(png)]) == 0
    text = capsys.readouterr().out
    assert "84 triangles" in text and "navigable" in text and "islands     1:" in text
    image = np.asarray(Image.open(png))
    assert image.ndim == 3 and image.shape[2] == 3
    assert image.shape[0] > 100 and image.shape[1] > 100  # 10.8 m / 0.1 m + margins
    assert len(np.unique(image.reshape(-1, 3), axis=0)) >= 3  # blocked, free, navigable


def bad_inputs(tmp_path, shared_scenes):
    corrupt = tmp_path / "corrupt.glb"
    corrupt.write_bytes(b"glTF but not really")
    empty = tmp_path / "empty.obj"
    empty.write_text("# no faces\n")
    wrong_dtype = tmp_path / "floats.npy"
    np.save(wrong_dtype, np.zeros((8, 8), dtype=np.float64))
    return [
        (tmp_path / "missing.glb", "file not found"),
        (corrupt, "cannot read the mesh"),
        (empty, "the mesh is empty"),
        (shared_scenes / "chair.glb", "no floor"),
        (wrong_dtype, "dtype"),
    ]


def test_bad_input_exits_2_with_one_line(tmp_path, shared_scenes, capsys):
    for path, problem in bad_inputs(tmp_path, shared_scenes):
        assert main(["scene-info", str(path), "--json"]) == 2, path
        captured = capsys.readouterr()
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1, captured.err
        assert str(path) in lines[0] and problem in lines[0]
        if problem == "no floor":  # the mesh loaded: its figures are reported, then the error
            report = json.loads(captured.out)
            assert report["triangles"] > 0 and len(report["bounds"]) == 2 and "no floor" in report["error"]
        else:
            assert captured.out == ""


def test_bad_input_through_the_console_entry_point(tmp_path, shared_scenes):
    path, problem = bad_inputs(tmp_path, shared_scenes)[3]  # the chair: no floor
    proc = subprocess.run([sys.executable, "-m", "falcon.cli.data", "scene-info", str(path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [proc.stderr.strip()]
    assert "Traceback" not in proc.stderr and problem in proc.stderr and str(path) in proc.stderr


def test_bad_arguments_exit_2(tmp_path):
    with pytest.raises(SystemExit) as info:
        main(["scenes", "--family", "castle", "--out", str(tmp_path)])
    assert info.value.code == 2
    with pytest.raises(SystemExit) as info:
        main(["scene-info", "x.glb", "--cell", "-1"])
    assert info.value.code == 2

"""``falcon-data render-episode``: a PNG of a real episode (top-down paths + depth strip), and its errors."""

from __future__ import annotations

import numpy as np
import pytest
from env_fixtures import TINY_EXTRA, tiny_config
from PIL import Image

from falcon.cli.data import main
from falcon.cli.data_render import (
    draw_episode,
    frame_steps,
    one_episode_world,
    record_episode,
)
from falcon.envs.make_env import make_env


def _args(data_dir, out, *extra):
    return ["render-episode", "--dataset", "social-proc-home", "--split", "val", "--data-dir", str(data_dir),
            "--num-scenes", str(TINY_EXTRA["num_scenes"]), "--episodes-per-scene", str(TINY_EXTRA["episodes_per_scene"]),
            "--resolution", "16", "--out", str(out), *extra]


@pytest.mark.parametrize("policy", ["astar", "random"])
def test_writes_a_png_of_the_episode(tiny_world, tiny_data_dir, tmp_path, capsys, policy):
    out = tmp_path / "episode.png"
    assert main(_args(tiny_data_dir, out, "--episode", "5", "--policy", policy, "--steps", "40", "--frames", "4")) == 0
    line = capsys.readouterr().out
    assert f"episode {tiny_world.episodes[5].episode_id} " in line and str(out) in line
    image = np.asarray(Image.open(out).convert("RGB"), dtype=np.float64)
    assert image.shape[0] >= 600 and image.shape[1] >= 600
    # the map and the depth strip are drawn: many distinct colours, not a blank canvas
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 200
    assert not list(tmp_path.glob(".*"))  # no temporary file left behind (atomic write)


def test_episode_id_selects_the_same_episode(tiny_world, tiny_data_dir, tmp_path, capsys):
    wanted = tiny_world.episodes[3].episode_id
    assert main(_args(tiny_data_dir, tmp_path / "a.png", "--episode-id", wanted, "--steps", "3")) == 0
    assert f"episode {wanted} ({tiny_world.episodes[3].scene_id})" in capsys.readouterr().out


def test_trace_follows_the_episode(tiny_world, tiny_data_dir):
    env = make_env(tiny_config(tiny_data_dir, max_steps=300), world=one_episode_world(tiny_world, 5))
    trace = record_episode(env, "astar", 300)
    ep = tiny_world.episodes[5]
    assert trace.episode_id == ep.episode_id
    np.testing.assert_allclose(trace.poses[0, :2], ep.start, atol=1e-5)
    n = ep.human_num
    assert trace.human_mask.sum() == n
    np.testing.assert_allclose(trace.humans[0, :n], ep.human_waypoints[:, 0], atol=1e-5)
    steps = len(trace.poses) - 1
    assert trace.depth.shape == (steps + 1, 16, 16) and trace.humans.shape[0] == steps + 1
    assert trace.metrics["num_steps"] == steps
    assert trace.end in ("STOP", "human collision", "max steps")
    if trace.end == "STOP":  # A* stops only within the success distance
        assert trace.metrics["success"] == 1.0
        assert np.linalg.norm(trace.poses[-1, :2] - ep.goal) < 0.3
    png = draw_episode(trace, env.base_env.sim.world.navgrids[0], frames=6, policy="astar")
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_frame_steps_spread_over_the_episode():
    assert frame_steps(101, 5).tolist() == [0, 25, 50, 75, 100]
    assert frame_steps(3, 8).tolist() == [0, 1, 2]


@pytest.mark.parametrize("extra, message", [
    (["--episode", "99"], "--episode"),
    (["--episode-id", "no-such-id"], "--episode-id"),
])
def test_bad_episode_exits_2(tiny_world, tiny_data_dir, tmp_path, capsys, extra, message):
    assert main(_args(tiny_data_dir, tmp_path / "x.png", *extra)) == 2
    err = capsys.readouterr().err
    assert message in err and "error" in err


def test_bad_output_exits_2(tiny_data_dir, tmp_path, capsys):
    assert main(_args(tiny_data_dir, tmp_path / "x.jpg", "--episode", "0")) == 2
    assert "--out" in capsys.readouterr().err
    assert main(_args(tiny_data_dir, tmp_path / "missing" / "x.png", "--episode", "0")) == 2
    assert "does not exist" in capsys.readouterr().err


def test_needs_an_episode(tiny_data_dir, tmp_path):
    with pytest.raises(SystemExit):
        main(_args(tiny_data_dir, tmp_path / "x.png"))

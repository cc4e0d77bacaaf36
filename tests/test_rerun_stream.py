"""The rerun debug stream: a short stream is a valid .rrd holding the expected entity paths."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
import torch

from falcon.viz.rerun_stream import RerunRecorder
from rerun_helpers import RERUN, small_val_env


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    return small_val_env(tmp_path_factory.mktemp("data"))


def _entity_paths(path: Path) -> str:
    out = subprocess.run([str(RERUN), "rrd", "print", "--verbose", str(path)], capture_output=True, text=True, check=True)
    return out.stdout + out.stderr


def test_stream_is_valid_and_has_entities(env, tmp_path):
    torch.manual_seed(0)
    rollout = env.rollout(30, break_when_any_done=False)
    path = tmp_path / "debug.rrd"
    rec = RerunRecorder(path, env, env_indices=[0, 1], max_episodes=3)
    rec.log_rollout(rollout)
    rec.close()
    assert path.stat().st_size > 10_000
    subprocess.run([str(RERUN), "rrd", "verify", str(path)], check=True, capture_output=True)
    listing = _entity_paths(path)
    for entity in ("episode_0000/world/scene", "episode_0000/world/robot", "episode_0000/world/robot_path",
                   "episode_0000/world/humans", "episode_0000/world/human_futures", "episode_0000/depth",
                   "episode_0000/map/occupancy", "episode_0000/reward/total", "episode_0000/reward/proximity",
                   "episode_0000/reward/pointnav", "episode_0002/world/goal"):
        assert entity in listing, entity
    # max_episodes caps the number of episodes written
    assert "episode_0003" not in listing


def test_a_lidar_only_velocity_stream_shows_the_returns_and_the_commands(tmp_path):
    env = small_val_env(tmp_path / "data", sensors=["lidar"], action="velocity")
    torch.manual_seed(0)
    rollout = env.rollout(8, break_when_any_done=False)
    path = tmp_path / "lidar.rrd"
    rec = RerunRecorder(path, env, env_indices=[0], max_episodes=1)
    rec.log_rollout(rollout)
    rec.close()
    subprocess.run([str(RERUN), "rrd", "verify", str(path)], check=True, capture_output=True)
    listing = _entity_paths(path)
    for entity in ("episode_0000/world/lidar", "episode_0000/action/v", "episode_0000/action/omega",
                   "episode_0000/world/robot"):
        assert entity in listing, entity
    assert "episode_0000/depth" not in listing  # no camera in this env
    env.close()


def test_unknown_option_is_rejected(tmp_path):
    from falcon.errors import FalconInputError
    from falcon.viz.rerun_callback import RerunTrainingStream

    with pytest.raises(FalconInputError, match="viz.options"):
        RerunTrainingStream({"fps": 3}, tmp_path)

"""The training rerun stream in chunk files: finished chunks are readable while the run goes on; resume never overwrites."""

from __future__ import annotations

import subprocess
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

from falcon.viz.rerun_callback import RerunTrainingStream
from falcon.viz.rerun_stream import RerunRecorder
from rerun_helpers import RERUN, small_val_env


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    return small_val_env(tmp_path_factory.mktemp("data"))


@pytest.fixture(scope="module")
def rollout(env):
    torch.manual_seed(0)
    return env.rollout(30, break_when_any_done=False)


def _verifies(path: Path) -> bool:
    return subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True).returncode == 0


def _listing(path: Path) -> str:
    out = subprocess.run([str(RERUN), "rrd", "print", "--verbose", str(path)], capture_output=True, text=True, check=True)
    return out.stdout + out.stderr


def test_each_chunk_is_closed_readable_as_soon_as_its_episodes_end(env, rollout, tmp_path):
    rec = RerunRecorder(tmp_path / "debug.rrd", env, env_indices=[0, 1], max_episodes=None, episodes_per_file=1)
    rec.log_rollout(rollout)
    files = rec.files
    assert [p.name for p in files[:2]] == ["debug.0000.rrd", "debug.0001.rrd"] and len(files) >= 4
    still_open = {rec._file(chunk) for chunk in rec._streams}
    finished = [p for p in files if p not in still_open]
    assert finished and still_open  # (what a process killed now would leave)
    assert all(_verifies(p) for p in finished)
    assert not any(_verifies(p) for p in still_open)  # no footer yet: the reason for chunks
    rec.close()
    assert all(_verifies(p) for p in files)
    listing = _listing(files[1])
    assert "episode_0001/world/robot" in listing and "episode_0001/world/scene" in listing
    assert "episode_0000/" not in listing and "episode_0002/" not in listing  # one episode per file


def test_a_resumed_run_writes_after_the_chunks_already_there(env, rollout, tmp_path):
    trainer = SimpleNamespace(env=env, aux_heads=None, net=None)
    done = rollout["next", "done"].squeeze(-1)
    started = 2 + int(done[:, :13].sum())  # episodes the first 14 steps start (2 envs)
    chunks = -(-started // 2)
    # the cap leaves one episode to the resumed run: max_episodes counts over resumes
    options = {"env_indices": [0, 1], "max_episodes": 2 * chunks + 1, "episodes_per_file": 2}
    first = RerunTrainingStream(options, tmp_path)
    first(rollout[:, :14], {"trainer": trainer})
    first.close()
    before = {p.name: p.read_bytes() for p in tmp_path.glob("debug.*.rrd")}
    assert sorted(before) == [f"debug.{k:04d}.rrd" for k in range(chunks)]

    resumed = RerunTrainingStream(options, tmp_path)  # a resumed run, in the same folder
    resumed(rollout[:, 14:], {"trainer": trainer})
    resumed.close()
    assert {name: (tmp_path / name).read_bytes() for name in before} == before  # not overwritten
    new = sorted(p.name for p in tmp_path.glob("debug.*.rrd") if p.name not in before)
    assert new == [f"debug.{chunks:04d}.rrd"]
    assert all(_verifies(tmp_path / name) for name in [*before, *new])
    listing = _listing(tmp_path / new[0])
    assert f"episode_{2 * chunks:04d}/world/robot" in listing and f"episode_{2 * chunks + 1:04d}" not in listing


def test_episodes_per_file_must_be_a_positive_integer(tmp_path):
    from falcon.errors import FalconInputError

    with pytest.raises(FalconInputError, match="viz.options.episodes_per_file"):
        RerunTrainingStream({"episodes_per_file": 0}, tmp_path)

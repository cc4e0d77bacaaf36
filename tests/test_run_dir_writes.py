"""A run folder that cannot be written stops training before any work; a full disk mid-run is one line, exit 2."""

from __future__ import annotations

import errno
import os
import subprocess
import sys

import pytest

import falcon.atomic
from falcon.errors import FalconInputError
from falcon.trainer.loggers import RunLogger
from falcon.trainer.ppo_loop import PPOTrainer
from falcon.trainer.run_dir import RunWriteError
from fake_socialnav_env import make_fake_env
from trainer_helpers import tiny_config


def _no_space(*args, **kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_an_unwritable_run_folder_fails_before_any_work(tmp_path):
    (tmp_path / "file").write_text("not a folder")
    built = []

    def factory(*args):
        built.append(args)
        return make_fake_env(*args)

    with pytest.raises(FalconInputError, match="the run folder cannot be written.*hydra.run.dir"):
        PPOTrainer(tiny_config(), tmp_path / "file" / "run", env_factory=factory)
    assert built == []  # (nothing was built)


def test_a_full_disk_at_a_checkpoint_stops_with_one_line_and_leaves_no_partial_file(tmp_path, monkeypatch):
    trainer = PPOTrainer(tiny_config(updates=4, checkpoint_every=2), tmp_path, env_factory=make_fake_env)
    monkeypatch.setattr(falcon.atomic.os, "fsync", _no_space)  # the write fails once its bytes are out
    with pytest.raises(RunWriteError) as err:
        trainer.train()
    message = str(err.value)
    assert "\n" not in message and "full_000002.pt" in message and "No space left on device" in message
    assert "resume=true" in message and err.value.errno == errno.ENOSPC
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == []  # no temporary file left
    assert trainer.collection.collector is None  # shut down on the way out


def test_a_full_disk_for_the_metrics_is_one_line(tmp_path, monkeypatch):
    trainer = PPOTrainer(tiny_config(updates=4, checkpoint_every=2), tmp_path, env_factory=make_fake_env)
    monkeypatch.setattr(RunLogger, "log", _no_space)
    with pytest.raises(RunWriteError, match=r"cannot write the metrics row .*metrics.jsonl \(No space left on device\)"):
        trainer.train()


CLI = """
import errno, os, sys
import falcon.atomic

def no_space(fd):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

falcon.atomic.os.fsync = no_space
from falcon.cli.train import main
sys.argv = ["falcon-train", *sys.argv[1:]]
main()
"""


def test_falcon_train_on_a_full_disk_prints_one_line_and_exits_2(tmp_path):
    args = ["experiment=quickstart", "model=tiny", "+model.overrides.hidden_size=16", "env.num_envs=2",
            "env.resolution=16", "env.max_steps=20", "+env.extra.num_scenes=1", "+env.extra.episodes_per_scene=2",
            "trainer.rollout_length=8", "trainer.total_frames=32", "trainer.checkpoint_every=1", "trainer.num_threads=1",
            "trainer.num_minibatches=1", "trainer.validation.episodes=0", "logger.progress_bar=false",
            f"env.data_dir={tmp_path / 'data'}"]
    # the dataset is written atomically too: a first run builds it, before the disk "fills up"
    built = subprocess.run([sys.executable, "-m", "falcon.cli.train", *args, f"hydra.run.dir={tmp_path / 'run'}"],
                           cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert built.returncode == 0, built.stderr[-3000:]
    out = subprocess.run([sys.executable, "-c", CLI, *args, f"hydra.run.dir={tmp_path / 'full'}"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 2, out.stderr[-3000:]
    assert "Traceback" not in out.stderr
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("falcon-train: error: cannot write the checkpoint "), out.stderr
    assert "No space left on device" in lines[0]

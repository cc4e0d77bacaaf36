"""SIGKILL mid-run, resume=true: the following updates equal those of an uninterrupted run."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from falcon.runfiles import read_json, read_metrics, training_seconds
from falcon.trainer.ppo_loop import PPOTrainer
from resume_worker import UPDATES, config, env_factory

WORKER = Path(__file__).resolve().parent / "resume_worker.py"
KILL_AT = 5  # updates done when the process dies; the newest checkpoint is then update 4


def _worker(run_dir: Path, resume: bool, kill_at: int, env: str, data_dir: Path) -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(WORKER), str(run_dir), "1" if resume else "0", str(kill_at), env, str(data_dir)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=dict(os.environ, PYTHONHASHSEED="0"))


def _deterministic(row: dict) -> dict:
    return {k: v for k, v in row.items() if not k.startswith(("time/", "fps/", "memory/"))}  # (measured, not computed)


@pytest.mark.parametrize("env", ["fake", "real"])
def test_killed_and_resumed_run_matches_an_uninterrupted_one(tmp_path, env):
    reference_dir, killed_dir, data_dir = tmp_path / "reference", tmp_path / "killed", tmp_path / "data"
    PPOTrainer(config(False, env, str(data_dir)), reference_dir, env_factory=env_factory(env)).train()
    reference = read_metrics(reference_dir / "metrics.jsonl")
    assert [r["update"] for r in reference] == list(range(1, UPDATES + 1))
    assert sum(r["episode/count"] for r in reference) > 0  # episodes ended (and were reset) along the way

    died = _worker(killed_dir, False, KILL_AT, env, data_dir)
    assert died.returncode == -signal.SIGKILL, died.stderr[-2000:]
    assert [r["update"] for r in read_metrics(killed_dir / "metrics.jsonl")] == list(range(1, KILL_AT + 1))
    assert (killed_dir / "checkpoints" / "full_000004.pt").is_file()
    assert not (killed_dir / "summary.json").exists()

    resumed = _worker(killed_dir, True, -1, env, data_dir)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    rows = read_metrics(killed_dir / "metrics.jsonl")
    assert [r["update"] for r in rows] == list(range(1, UPDATES + 1))  # row 5 of the killed run was replaced
    for got, want in zip(rows, reference, strict=True):
        assert _deterministic(got) == _deterministic(want), f"update {got['update']} differs"
    assert "train/loss_aux_count" in rows[-1]
    # The summary's training time counts both segments' updates; wall_seconds only the resumed process's.
    summary = read_json(killed_dir / "summary.json")
    first_segment = training_seconds(rows[:KILL_AT - 1])[-1]
    assert summary["training_seconds"] == pytest.approx(training_seconds(rows)[-1])
    assert summary["training_seconds"] > first_segment > 0

"""Ctrl-C / SIGTERM mid-training: the update in progress finishes, a full checkpoint is written, resume continues it."""

from __future__ import annotations

import json
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from falcon.runfiles import read_metrics
from falcon.trainer.checkpoint import load_full_checkpoint
from falcon.trainer.interrupts import InterruptGuard, StopNow, TrainingInterrupted
from falcon.trainer.ppo_loop import PPOTrainer
from fake_socialnav_env import make_fake_env
from trainer_helpers import tiny_config

FRAMES_PER_UPDATE = 4 * 16  # env.num_envs * trainer.rollout_length below
TINY = [
    "experiment=quickstart", "model=tiny", "+model.overrides.hidden_size=16", "env.num_envs=4", "env.resolution=16",
    "env.max_steps=20", "+env.extra.num_scenes=1", "+env.extra.episodes_per_scene=4", "trainer.rollout_length=16",
    f"trainer.total_frames={FRAMES_PER_UPDATE * 10_000}", "trainer.checkpoint_every=1000", "trainer.num_threads=1",
    "trainer.validation.episodes=0", "logger.progress_bar=false",
]


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    """The dataset, built by a one-update run (its progress bar is then not in the interrupted runs' stderr)."""
    data, warm = tmp_path_factory.mktemp("falcon-data"), tmp_path_factory.mktemp("warm-up")
    cmd = [sys.executable, "-m", "falcon.cli.train", *TINY, f"env.data_dir={data}", f"hydra.run.dir={warm}",
           f"trainer.total_frames={FRAMES_PER_UPDATE}"]
    done = subprocess.run(cmd, cwd=warm, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    return data


def _start(run_dir: Path, data_dir: Path, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "falcon.cli.train", *TINY, f"env.data_dir={data_dir}", f"hydra.run.dir={run_dir}", *extra]
    # a session of its own: the signal goes to the whole process group, as a terminal's Ctrl-C does
    return subprocess.Popen(cmd, cwd=run_dir.parent, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _interrupt_after_first_update(proc: subprocess.Popen, run_dir: Path, sig: int, group: bool) -> tuple[str, str]:
    metrics = run_dir / "metrics.jsonl"
    deadline = time.monotonic() + 240
    while not (metrics.is_file() and read_metrics(metrics)):
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        assert time.monotonic() < deadline, "no update logged in time"
        time.sleep(0.05)
    (os.killpg if group else os.kill)(proc.pid, sig)
    try:
        return proc.communicate(timeout=240)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail(f"still running 240 s after {signal.Signals(sig).name}: {proc.communicate()[1][-3000:]}")


def _group_is_gone(pgid: int, timeout: float = 20.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.1)
    return False


def _check_interrupted(proc, out: str, err: str, run_dir: Path, exit_code: int) -> tuple[int, list[str]]:
    assert proc.returncode == exit_code, err[-3000:]
    assert "Traceback" not in err, err[-3000:]
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("falcon-train: interrupted at update "), err[-3000:]
    update = int(lines[0].split("interrupted at update ")[1].split(";")[0])
    assert update >= 1
    payload = load_full_checkpoint(run_dir / "checkpoints" / f"full_{update:06d}.pt")  # present and loadable
    assert payload["counters"]["update"] == update and payload["counters"]["frames"] == update * FRAMES_PER_UPDATE
    assert [r["update"] for r in read_metrics(run_dir / "metrics.jsonl")] == list(range(1, update + 1))
    assert not (run_dir / "summary.json").exists()  # the summary marks a finished run
    command = shlex.split(lines[0].split("resume with: ", 1)[1])
    assert command[0] == "falcon-train" and command[-1] == "resume=true"
    return update, command[1:]


def test_sigterm_mid_training_checkpoints_exits_143_and_resume_continues(tmp_path, data_dir):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    proc = _start(run_dir, data_dir)
    out, err = _interrupt_after_first_update(proc, run_dir, signal.SIGTERM, group=False)  # `kill PID`
    update, overrides = _check_interrupted(proc, out, err, run_dir, exit_code=143)
    assert f"hydra.run.dir={run_dir}" in overrides and f"env.data_dir={data_dir}" in overrides

    # the printed command continues the run (a larger budget: a free key), from the interrupted update on
    budget = f"trainer.total_frames={FRAMES_PER_UPDATE * (update + 2)}"
    overrides = [budget if o.startswith("trainer.total_frames=") else o for o in overrides]
    resumed = subprocess.run([sys.executable, "-m", "falcon.cli.train", *overrides, "resume=true"], cwd=tmp_path,
                             capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["started_from"] == f"resume:{run_dir / 'checkpoints' / f'full_{update:06d}.pt'}"
    assert summary["updates"] == update + 2
    assert [r["update"] for r in read_metrics(run_dir / "metrics.jsonl")] == list(range(1, update + 3))


def test_ctrl_c_with_worker_processes_stops_them_without_tracebacks(tmp_path, data_dir):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    proc = _start(run_dir, data_dir, "collector=multiprocess", "collector.num_workers=2",
                  "collector.max_worker_restarts=0")  # (a worker lost to the signal would end the run, exit 3)
    out, err = _interrupt_after_first_update(proc, run_dir, signal.SIGINT, group=True)  # a terminal's Ctrl-C
    _check_interrupted(proc, out, err, run_dir, exit_code=130)
    assert "worker died" not in out  # the workers ignored it: the trainer finished the update with them
    assert _group_is_gone(proc.pid), "a collection worker outlived the trainer"


def test_a_second_signal_stops_at_once_without_a_new_checkpoint(tmp_path):
    cfg = tiny_config("interrupt", updates=50, checkpoint_every=2)
    before = signal.getsignal(signal.SIGINT)  # an earlier test (ray.init) may have installed its own

    def ctrl_c_twice(batch, info):  # mid-update (collected, not yet trained on), at update 3
        if info["update"] == 3:
            os.kill(os.getpid(), signal.SIGINT)
            os.kill(os.getpid(), signal.SIGINT)

    trainer = PPOTrainer(cfg, tmp_path, env_factory=make_fake_env, callbacks=[ctrl_c_twice])
    with pytest.raises(TrainingInterrupted) as stop:
        trainer.train()
    assert stop.value.checkpoint is None and stop.value.exit_code == 130 and stop.value.update == 3
    assert [u for u, _ in trainer.checkpoints.full_checkpoints()] == [2]  # the boundary's checkpoint only
    assert trainer.collection.collector is None  # the collector was shut down on the way out
    assert signal.getsignal(signal.SIGINT) is before  # the handlers are restored


def test_one_signal_lets_the_update_finish_and_checkpoints_it(tmp_path):
    cfg = tiny_config("interrupt", updates=50, checkpoint_every=10)
    before = signal.getsignal(signal.SIGTERM)  # an earlier test (ray.init) may have installed its own

    def sigterm(batch, info):
        if info["update"] == 2:
            os.kill(os.getpid(), signal.SIGTERM)

    trainer = PPOTrainer(cfg, tmp_path, env_factory=make_fake_env, callbacks=[sigterm])
    with pytest.raises(TrainingInterrupted) as stop:
        trainer.train()
    assert stop.value.exit_code == 143 and stop.value.update == 3  # update 3 (in progress at the signal) finished
    assert stop.value.checkpoint == trainer.checkpoints.full_path(3)
    assert load_full_checkpoint(stop.value.checkpoint)["counters"]["update"] == 3
    assert signal.getsignal(signal.SIGTERM) is before


def test_guard_outside_the_main_thread_leaves_signals_alone():
    import threading

    seen = []

    def body():
        with InterruptGuard() as guard:
            seen.append(guard._previous)

    thread = threading.Thread(target=body)
    thread.start()
    thread.join()
    assert seen == [{}]
    with InterruptGuard() as guard:
        guard.immediate = True
        with pytest.raises(StopNow):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)  # (the handler runs between bytecodes of the main thread)

"""trainer.policy_lag=1: batch k+1 is collected, in a worker process, by the weights before update k; resume stays exact."""

from __future__ import annotations

import copy
import logging
import os
import signal
import subprocess
import sys

import pytest
import torch
from tensordict import TensorDict
from trainer_helpers import tiny_config
from worker_envs import WORKER_PID, make_pid_env

from falcon import keys
from falcon.checkpoints import load_policy_checkpoint
from falcon.errors import FalconInputError
from falcon.runfiles import read_metrics
from falcon.trainer.build import config_summary
from falcon.trainer.checkpoint import load_full_checkpoint
from falcon.trainer.collection import CollectorFailure
from falcon.trainer.interrupts import TrainingInterrupted
from falcon.trainer.ppo_loop import PPOTrainer
from falcon.trainer.resume import config_differences


def _lag_config(name: str, updates: int, checkpoint_every: int, **kwargs):
    cfg = tiny_config(name, heads=("count",), num_envs=4, rollout=8, updates=updates,
                      checkpoint_every=checkpoint_every, **kwargs)
    cfg.trainer.policy_lag = 1
    return cfg


def _never(*_):
    raise AssertionError("the env must not be built for a bad config")


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def _deterministic(row: dict) -> dict:
    return {k: v for k, v in row.items() if not k.startswith(("time/", "fps/", "memory/"))}  # (measured, not computed)


@pytest.mark.parametrize("lag", [2, -1, True, 1.0, "1"])
def test_a_policy_lag_other_than_0_or_1_is_refused_before_any_work(tmp_path, lag):
    cfg = tiny_config("bad")
    cfg.trainer.policy_lag = lag
    with pytest.raises(FalconInputError, match=r"trainer\.policy_lag.*accepted: 0 \(collect, then update\) \| 1 \("):
        PPOTrainer(cfg, tmp_path, env_factory=_never)


def test_the_cli_refuses_a_bad_policy_lag_in_one_line(tmp_path):
    cmd = [sys.executable, "-m", "falcon.cli.train", "experiment=quickstart", "trainer.policy_lag=2",
           f"hydra.run.dir={tmp_path / 'run'}"]
    done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert done.returncode == 2, done.stderr[-2000:]
    assert len(lines) == 1 and lines[0].startswith("falcon-train: error:") and "trainer.policy_lag" in lines[0], lines


def _outputs(policy, weights: TensorDict, batch) -> tuple[torch.Tensor, torch.Tensor]:
    """The state values and the log-probabilities of the batch's actions under ``weights``, step by step."""
    weights.to_module(policy)
    flat = batch.reshape(-1)
    with torch.no_grad():
        out = policy(flat.select(*policy.in_keys).clone())
    log_prob = torch.distributions.Categorical(logits=out.get(keys.LOGITS)).log_prob(flat.get(keys.ACTION))
    return out.get(keys.STATE_VALUE), log_prob


def test_lag_one_collects_batch_k_plus_1_with_the_weights_before_update_k(tmp_path):
    cfg = _lag_config("lag", updates=5, checkpoint_every=3)  # segments: updates 0-2, 3-4
    cfg.trainer.lr = 1e-2  # (each update moves the weights visibly)
    seen = []

    def record(batch, info):  # after the batch, before its update: the learner holds the weights before update k
        trainer = info["trainer"]
        weights = TensorDict.from_module(trainer.parts.collect_policy).data.clone()
        seen.append((weights, batch.clone(), trainer.collection.batch_lag))

    trainer = PPOTrainer(cfg, tmp_path, env_factory=make_pid_env, callbacks=[record])
    trainer.train()
    assert [lag for *_, lag in seen] == [0, 1, 1, 0, 1]  # a segment's first batch is collected after its checkpoint
    assert [r["train/policy_lag"] for r in read_metrics(tmp_path / "metrics.jsonl")] == [0, 1, 1, 0, 1]
    pids = {int(pid) for _, batch, _ in seen for pid in batch.get(WORKER_PID).unique()}
    assert len(pids) == 1 and os.getpid() not in pids  # collection.backend=local collected in one other process
    policy = copy.deepcopy(trainer.parts.collect_policy)
    for update, (weights, batch, lag) in enumerate(seen):
        behaviour_value, behaviour_log_prob = _outputs(policy, seen[update - lag][0], batch)
        assert (behaviour_value - batch.reshape(-1).get(keys.STATE_VALUE)).abs().max() < 1e-5, update
        # PPO's ratio divides by the behaviour policy's probability, recorded at collection time
        assert (behaviour_log_prob - batch.reshape(-1).get(keys.ACTION_LOG_PROB)).abs().max() < 1e-5, update
        if lag:  # not the weights the learner held when the batch arrived
            learner_value, _ = _outputs(policy, weights, batch)
            assert (learner_value - batch.reshape(-1).get(keys.STATE_VALUE)).abs().max() > 1e-3, update
    assert _gone(pids.pop())  # the worker process was stopped at the end


class _Crash(RuntimeError):
    pass


def _backend_config(backend: str, updates: int, every: int):
    cfg = _lag_config("lag", updates, every)
    if backend == "multiprocess":
        cfg.collector.backend, cfg.collector.num_workers = "multiprocess", 2
    return cfg


@pytest.mark.parametrize("backend", ["local", "multiprocess"])
def test_a_lag_one_run_crashed_and_resumed_equals_the_uninterrupted_one(tmp_path, backend):
    updates, every = 7, 3  # segments 0-2, 3-5, 6
    PPOTrainer(_backend_config(backend, updates, every), tmp_path / "reference", env_factory=make_pid_env).train()
    reference = read_metrics(tmp_path / "reference" / "metrics.jsonl")
    assert [r["train/policy_lag"] for r in reference] == [0, 1, 1, 0, 1, 1, 0]

    def crash(batch, info):
        if info["update"] == 4:  # updates 0-3 done (newest checkpoint: 3), the batch of update 5 in flight
            raise _Crash

    crashed = PPOTrainer(_backend_config(backend, updates, every), tmp_path / "crashed", env_factory=make_pid_env,
                         callbacks=[crash])
    with pytest.raises(_Crash):
        crashed.train()
    assert crashed.collection.collector is None  # the batch in flight was waited for and the worker stopped
    resumed_cfg = _backend_config(backend, updates, every)
    resumed_cfg.resume = True
    PPOTrainer(resumed_cfg, tmp_path / "crashed", env_factory=make_pid_env).train()
    rows = read_metrics(tmp_path / "crashed" / "metrics.jsonl")
    assert [r["update"] for r in rows] == list(range(1, updates + 1))
    for got, want in zip(rows, reference, strict=True):
        assert _deterministic(got) == _deterministic(want), f"update {got['update']} differs"
    final = [load_policy_checkpoint(d / "checkpoints" / "policy_final.pt")["network"]
             for d in (tmp_path / "reference", tmp_path / "crashed")]
    assert final[0].keys() == final[1].keys()
    assert all(torch.equal(final[0][k], final[1][k]) for k in final[0])  # bitwise


def test_a_signal_with_a_batch_in_flight_checkpoints_the_update_and_stops_the_worker(tmp_path):
    cfg = _lag_config("interrupt", updates=50, checkpoint_every=10)
    before = signal.getsignal(signal.SIGTERM)
    pids = []

    def sigterm(batch, info):
        pids.append(int(batch.get(WORKER_PID)[0, 0, 0]))
        if info["update"] == 1:  # the batch of update 2 is being collected
            os.kill(os.getpid(), signal.SIGTERM)

    trainer = PPOTrainer(cfg, tmp_path, env_factory=make_pid_env, callbacks=[sigterm])
    with pytest.raises(TrainingInterrupted) as stop:
        trainer.train()
    assert stop.value.exit_code == 143 and stop.value.update == 2  # update 1 (in progress at the signal) finished
    assert load_full_checkpoint(stop.value.checkpoint)["counters"]["update"] == 2
    assert trainer.collection.collector is None and _gone(pids[0])
    assert signal.getsignal(signal.SIGTERM) is before

    resumed = _lag_config("interrupt", updates=4, checkpoint_every=10)
    resumed.resume = True
    summary = PPOTrainer(resumed, tmp_path, env_factory=make_pid_env).train()
    assert summary["updates"] == 4
    assert [r["train/policy_lag"] for r in read_metrics(tmp_path / "metrics.jsonl")] == [0, 1, 0, 1]


def _kill_worker_at(update: int):
    def kill(batch, info):
        if info["update"] == update:  # while the next batch is being collected by that worker
            os.kill(int(batch.get(WORKER_PID)[0, 0, 0]), signal.SIGKILL)
    return kill


def test_a_worker_lost_with_a_batch_in_flight_stops_the_run_with_a_checkpoint(tmp_path):
    cfg = _lag_config("lost", updates=20, checkpoint_every=10)
    cfg.collector.max_worker_restarts = 0
    trainer = PPOTrainer(cfg, tmp_path, env_factory=make_pid_env, callbacks=[_kill_worker_at(1)])
    with pytest.raises(CollectorFailure, match=r"max_worker_restarts=0.*wrote the full checkpoint") as failure:
        trainer.train()
    assert trainer.update in (2, 3)  # the loss surfaces with the batch in flight, or at the next weight sync
    assert trainer.checkpoints.full_path(trainer.update).is_file()
    assert str(trainer.checkpoints.full_path(trainer.update)) in str(failure.value)
    assert trainer.collection.collector is None


def test_a_worker_lost_with_a_batch_in_flight_is_replaced_and_the_run_goes_on(tmp_path, caplog):
    cfg = _lag_config("replaced", updates=4, checkpoint_every=10)
    with caplog.at_level(logging.WARNING, logger="falcon.trainer.collection"):
        summary = PPOTrainer(cfg, tmp_path, env_factory=make_pid_env, callbacks=[_kill_worker_at(1)]).train()
    assert summary["updates"] == 4
    assert "restart 1 of at most 3" in caplog.text


def test_a_run_saved_before_policy_lag_existed_resumes_at_lag_0_and_names_lag_1():
    saved = config_summary(tiny_config("old"))
    del saved["trainer"]["policy_lag"]  # a checkpoint written before the field
    assert config_differences(saved, config_summary(tiny_config("old"))) == {}  # its default computes as before
    given = tiny_config("old")
    given.trainer.policy_lag = 1
    assert config_differences(saved, config_summary(given)) == {"trainer.policy_lag": ("(not set)", 1)}
    given.trainer.lr = 1.0  # (any other key still counts)
    assert "trainer.lr" in config_differences(saved, config_summary(given))

"""collector.backend=ray on a local Ray cluster bound to loopback: frames from every worker, synced weights,
a killed worker replaced, and (past collector.max_worker_restarts) a clean stop that resume=true continues exactly.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from trainer_helpers import tiny_config
from worker_envs import WORKER_PID, make_pid_env

from falcon.runfiles import read_metrics
from falcon.trainer.collection import CollectorFailure
from falcon.trainer.collection.ray import ensure_ray
from falcon.trainer.ppo_loop import PPOTrainer

ray = pytest.importorskip("ray")

TESTS = Path(__file__).resolve().parent


@pytest.fixture(scope="module", autouse=True)
def local_cluster():
    """Two CPUs on 127.0.0.1; the actors import the test helpers (worker_envs.py) through PYTHONPATH."""
    if ray.is_initialized():
        ray.shutdown()
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(TESTS), old) if p)  # inherited by the Ray processes
    try:
        assert ensure_ray(None, num_cpus=2)
        assert ray.util.get_node_ip_address() == "127.0.0.1"
        assert ray.cluster_resources()["CPU"] == 2
        yield
    finally:
        ray.shutdown()
        if old is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = old


def _ray_config(name: str, updates: int, restarts: int = 3):
    cfg = tiny_config(name, heads=("count",), num_envs=4, rollout=8, updates=updates, checkpoint_every=2)
    cfg.collector.backend, cfg.collector.num_workers, cfg.collector.max_worker_restarts = "ray", 2, restarts
    return cfg


def _workers_match_the_learner(trainer) -> bool:
    learner = trainer.collection.weights()
    remote = [TensorDict.from_module(p).data for p in trainer.collection.worker_policies()]
    return len(remote) == 2 and all(torch.equal(w[k], learner[k]) for w in remote for k in learner.keys(True, True))


def test_ray_workers_collect_with_synced_weights_and_a_killed_worker_is_replaced(tmp_path, caplog):
    seen = []

    def check(batch, info):
        trainer = info["trainer"]
        pids = batch.get(WORKER_PID)[..., 0]
        seen.append((info["update"], tuple(batch.shape), int(pids[0, 0]), int(pids[2, 0]),
                     bool((pids[:2] == pids[0, 0]).all() and (pids[2:] == pids[2, 0]).all()),
                     _workers_match_the_learner(trainer)))
        if info["update"] == 2:
            ray.kill(trainer.collection.collector.remote_collectors[1])  # mid-run, while the learner holds a batch

    with caplog.at_level(logging.WARNING, logger="falcon.trainer.collection"):
        summary = PPOTrainer(_ray_config("ray", updates=5), tmp_path, env_factory=make_pid_env,
                             callbacks=[check]).train()
    assert summary["frames"] == 5 * 32 and summary["updates"] == 5  # the run was not lost
    assert "restart 1 of at most 3" in caplog.text
    assert [s[0] for s in seen] == [0, 1, 2, 3, 4]
    for update, shape, first, second, rows_per_worker, synced in seen:
        assert shape == (4, 8) and rows_per_worker and synced, update
        assert len({first, second, os.getpid()}) == 3  # both workers sent frames; neither is the learner's process
    before, after = {s[2:4] for s in seen[:3]}, {s[2:4] for s in seen[3:]}
    assert len(before) == len(after) == 1 and before != after  # the same two actors, then two new ones


def test_past_the_restart_limit_the_run_stops_with_a_checkpoint_that_resumes_exactly(tmp_path):
    PPOTrainer(_ray_config("stop", updates=5), tmp_path / "reference", env_factory=make_pid_env).train()
    reference = read_metrics(tmp_path / "reference" / "metrics.jsonl")

    def kill(batch, info):
        if info["update"] == 1:  # found dead when the weights go out; the run stops before update 3's collection
            ray.kill(info["trainer"].collection.collector.remote_collectors[0])

    run_dir = tmp_path / "killed"
    with pytest.raises(CollectorFailure, match=r"max_worker_restarts=0.*update 2.*full_000002\.pt.*resume=true"):
        PPOTrainer(_ray_config("stop", updates=5, restarts=0), run_dir, env_factory=make_pid_env,
                   callbacks=[kill]).train()
    assert (run_dir / "checkpoints" / "full_000002.pt").is_file()
    assert not (run_dir / "summary.json").exists()
    resumed = _ray_config("stop", updates=5, restarts=0)
    resumed.resume = True
    PPOTrainer(resumed, run_dir, env_factory=make_pid_env).train()
    rows = read_metrics(run_dir / "metrics.jsonl")
    assert [r["update"] for r in rows] == [1, 2, 3, 4, 5]
    for got, want in zip(rows, reference, strict=True):
        got = {k: v for k, v in got.items() if not k.startswith(("time/", "fps/", "memory/"))}
        want = {k: v for k, v in want.items() if not k.startswith(("time/", "fps/", "memory/"))}
        assert got == want, f"update {got['update']} differs"

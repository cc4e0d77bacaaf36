"""Collector backends: configs, validation, worker env factories, and the multi-process backend end to end.

The Ray backend has its own file (tests/test_ray_backend.py, needs ray).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import logging
import os
import pickle
import signal

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from trainer_helpers import tiny_config
from worker_envs import WORKER_PID, make_pid_env

from falcon import keys
from falcon.cli.train import CONF_DIR
from falcon.sim.camera.depth import available_cores
from falcon.errors import FalconInputError
from falcon.runfiles import read_metrics
from falcon.trainer.build import build_training
from falcon.trainer.collection import BACKENDS as BUILDERS
from falcon.trainer.collection.local import LocalCollection, local_devices
from falcon.trainer.collection.workers import SeededWorkerEnv, worker_env_factories, worker_renderer_threads
from falcon.trainer.config import (
    COLLECTOR_BACKENDS,
    CollectorConfig,
    register_configs,
    to_train_config,
    validate_config,
)
from falcon.trainer.ppo_loop import PPOTrainer

BACKENDS = sorted(p.stem for p in (CONF_DIR / "collector").glob("*.yaml"))


def test_collector_group_ships_every_backend_with_every_field_commented():
    assert BACKENDS == ["local", "multiprocess", "ray"]
    fields = {f.name for f in dataclasses.fields(CollectorConfig)}
    for name in BACKENDS:
        path = CONF_DIR / "collector" / f"{name}.yaml"
        assert set(OmegaConf.load(path).keys() or ()) <= fields, path.name  # a YAML holds what it changes
        for line in path.read_text().splitlines():
            if line and not line.startswith("#"):
                assert "#" in line, f"{path.name}: {line}"


def test_the_dispatch_table_has_one_builder_per_shipped_backend():
    assert sorted(BUILDERS) == BACKENDS == sorted(COLLECTOR_BACKENDS)
    assert {name: f.__module__ for name, f in BUILDERS.items()} == {
        name: f"falcon.trainer.collection.{name}" for name in BACKENDS}  # one backend a file
    cfg = tiny_config("local", num_envs=2, rollout=4)
    collection = BUILDERS["local"](cfg, build_training(cfg, make_pid_env))
    assert isinstance(collection, LocalCollection) and collection.frames_per_batch == 8


@pytest.mark.parametrize("backend", BACKENDS)
def test_each_backend_composes_and_validates(backend):
    register_configs()
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        composed = compose("config", overrides=["experiment=quickstart", f"collector={backend}"])
    cfg = to_train_config(composed)
    assert cfg.collector.backend == backend
    if backend == "ray" and importlib.util.find_spec("ray") is None:
        with pytest.raises(FalconInputError, match="collector.backend.*pip install"):
            validate_config(cfg)
    else:
        validate_config(cfg)


def _never(*_):
    raise AssertionError("the env must not be built for a bad config")


@pytest.mark.parametrize(("changes", "match"), [
    ({"backend": "mpi"}, "collector.backend.*local | multiprocess | ray"),
    ({"num_workers": 2}, "collector.num_workers.*collector=multiprocess"),  # local has one process
    ({"backend": "multiprocess", "num_workers": 3}, "collector.num_workers.*divisor of env.num_envs"),
    ({"backend": "multiprocess", "num_workers": 0}, "collector.num_workers"),
    ({"backend": "multiprocess", "worker_threads": 0}, "collector.worker_threads"),
    ({"max_worker_restarts": -1}, "collector.max_worker_restarts"),
    ({"cpus_per_worker": 0}, "collector.cpus_per_worker"),
    ({"ray_address": " "}, "collector.ray_address"),
])
def test_bad_collector_config_fails_before_any_work(tmp_path, changes, match):
    cfg = tiny_config("bad")
    for key, value in changes.items():
        setattr(cfg.collector, key, value)
    with pytest.raises(FalconInputError, match=match):
        PPOTrainer(cfg, tmp_path, env_factory=_never)


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the message of a machine without CUDA")
def test_cuda_without_a_gpu_is_refused_at_construction(tmp_path):
    cfg = tiny_config("cuda")
    cfg.trainer.device = "cuda"
    with pytest.raises(FalconInputError, match="trainer.device.*no CUDA device"):
        PPOTrainer(cfg, tmp_path, env_factory=_never)


def test_a_gpu_learner_keeps_the_simulator_on_the_cpu():
    assert local_devices("cpu") == {}
    devices = local_devices("cuda:1")
    assert devices["env_device"] == torch.device("cpu")
    assert devices["policy_device"] == devices["storing_device"] == torch.device("cuda:1")


def test_worker_env_factories_pickle_and_build_their_share():
    cfg = tiny_config("factories", num_envs=4)
    cfg.collector.backend, cfg.collector.num_workers = "multiprocess", 2
    parts = build_training(cfg, make_pid_env)
    factories = worker_env_factories(cfg, parts, make_pid_env)
    assert [f.env_cfg.num_envs for f in factories] == [2, 2] and len({f.seed for f in factories}) == 2
    # a null env.renderer_threads becomes each worker's share of the cores; a set one is kept
    assert cfg.env.renderer_threads is None
    assert [f.env_cfg.renderer_threads for f in factories] == [max(1, available_cores() // 2)] * 2
    cfg.env.renderer_threads = 3
    assert {f.env_cfg.renderer_threads for f in worker_env_factories(cfg, parts, make_pid_env)} == {3}
    cfg.env.renderer_threads, cfg.collector.backend, cfg.collector.cpus_per_worker = None, "ray", 2.5
    assert worker_renderer_threads(cfg) == 2
    cfg.collector.backend = "multiprocess"
    env = pickle.loads(pickle.dumps(factories[1]))()  # what a spawned worker does
    assert isinstance(env, SeededWorkerEnv) and tuple(env.batch_size) == (2,)
    td = env.reset()
    assert td.get(keys.IS_INIT).all() and "recurrent_state_h" in td.keys()  # the policy's transforms are there
    assert (td.get(WORKER_PID) == os.getpid()).all()
    env.set_seed(123)  # also seeds torch: the worker's policy copy samples from that RNG
    drawn = torch.rand(3)
    torch.manual_seed(123)
    assert torch.equal(drawn, torch.rand(3))


def _mp_config(name: str, updates: int = 5):
    cfg = tiny_config(name, heads=("count",), num_envs=4, rollout=8, updates=updates, checkpoint_every=2)
    cfg.collector.backend, cfg.collector.num_workers = "multiprocess", 2
    return cfg


class _Crash(RuntimeError):
    pass


def _deterministic(row: dict) -> dict:
    return {k: v for k, v in row.items() if not k.startswith(("time/", "fps/", "memory/"))}


def test_multiprocess_backend_collects_from_every_worker_with_the_learners_weights_and_resumes_exactly(tmp_path):
    batches = []

    def check(batch, info):
        trainer = info["trainer"]
        pids = batch.get(WORKER_PID)[..., 0]
        # the values were computed in the workers during collection: with the learner's (synced) weights
        # the learner recomputes the same values from the same inputs
        net = trainer.net
        with torch.no_grad():
            flat = batch.reshape(-1)
            recomputed = net.value(flat.select(*net.value.in_keys).clone()).get(keys.STATE_VALUE)
        batches.append((tuple(batch.shape), pids, float((recomputed - flat.get(keys.STATE_VALUE)).abs().max())))

    summary = PPOTrainer(_mp_config("mp"), tmp_path / "reference", env_factory=make_pid_env, callbacks=[check]).train()
    assert summary["frames"] == 5 * 32
    main_pid = os.getpid()
    for shape, pids, value_error in batches:
        assert shape == (4, 8)  # num_envs x T in total, whole sequences
        assert (pids == pids[:, :1]).all()  # a row is one sub-env of one worker, all T steps
        first, second = int(pids[0, 0]), int(pids[2, 0])
        assert (pids[:2] == first).all() and (pids[2:] == second).all()  # rows 0-1 from worker 0, rows 2-3 from worker 1
        assert len({first, second, main_pid}) == 3  # two worker processes, neither of them the learner's
        assert value_error < 1e-5
    assert len({int(pid) for _, p, _ in batches for pid in p[:, 0]}) == 2  # the same two workers for the whole run
    reference = read_metrics(tmp_path / "reference" / "metrics.jsonl")

    def crash(batch, info):
        if info["update"] == 3:  # updates 1-3 done, the newest checkpoint is update 2
            raise _Crash

    with pytest.raises(_Crash):
        PPOTrainer(_mp_config("mp"), tmp_path / "crashed", env_factory=make_pid_env, callbacks=[crash]).train()
    resumed_cfg = _mp_config("mp")
    resumed_cfg.resume = True
    PPOTrainer(resumed_cfg, tmp_path / "crashed", env_factory=make_pid_env).train()
    rows = read_metrics(tmp_path / "crashed" / "metrics.jsonl")
    assert [r["update"] for r in rows] == [1, 2, 3, 4, 5]
    for got, want in zip(rows, reference, strict=True):
        assert _deterministic(got) == _deterministic(want), f"update {got['update']} differs"


def test_a_killed_worker_process_is_replaced_and_the_run_goes_on(tmp_path, caplog):
    pids = []

    def kill(batch, info):
        pids.append(batch.get(WORKER_PID)[:, 0, 0].tolist())
        if info["update"] == 0:
            os.kill(pids[0][-1], signal.SIGKILL)  # worker 1, while the learner holds the batch

    with caplog.at_level(logging.WARNING, logger="falcon.trainer.collection"):
        summary = PPOTrainer(_mp_config("killed", updates=2), tmp_path, env_factory=make_pid_env,
                             callbacks=[kill]).train()
    assert summary["frames"] == 2 * 32
    assert "restart 1 of at most 3" in caplog.text
    assert not set(pids[0]) & set(pids[1]) and len(set(pids[1])) == 2  # two new workers for the second batch

"""trainer.policy_lag=1 under Hydra's joblib launcher: the collection worker starts inside a loky worker process.

A loky worker's global start method is ``"loky"``, whose pickler cannot send
the shared arrays torchrl gives its collector workers; the collection starts
them with ``"spawn"`` there (falcon/trainer/collection/multiprocess.py).
"""

from __future__ import annotations

import multiprocessing
import subprocess
import sys

import joblib.externals.loky.backend.context  # noqa: F401 (registers the "loky" start method)

from falcon.runfiles import read_json, read_metrics
from falcon.trainer.collection.multiprocess import torchrl_start_method

TINY = [
    "model=tiny", "+model.overrides.hidden_size=16", "aux.hidden_size=8", "aux.num_heads=2",
    "env.num_envs=4", "env.resolution=16", "env.max_steps=20",
    "+env.extra.num_scenes=1", "+env.extra.episodes_per_scene=4",
    "trainer.rollout_length=16", "trainer.total_frames=192", "trainer.checkpoint_every=2", "trainer.num_threads=1",
    "trainer.validation.episodes=0", "logger.progress_bar=false",
]


def test_a_pool_start_method_becomes_spawn_while_the_workers_start_and_is_restored_after():
    before = multiprocessing.get_start_method(allow_none=True)
    try:
        multiprocessing.set_start_method("loky", force=True)  # (what a loky worker runs with)
        with torchrl_start_method():
            assert multiprocessing.get_start_method() == "spawn"
        assert multiprocessing.get_start_method() == "loky"
        multiprocessing.set_start_method("fork", force=True)  # one torchrl supports is left as it is
        with torchrl_start_method():
            assert multiprocessing.get_start_method() == "fork"
    finally:
        multiprocessing.set_start_method(before, force=True)


def test_a_policy_lag_one_sweep_runs_under_the_joblib_launcher(tmp_path):
    sweep = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "falcon.cli.train", "-m", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2",
           "experiment=quickstart", *TINY, "trainer.policy_lag=1", "seed=0,1", f"env.data_dir={tmp_path / 'data'}",
           f"hydra.sweep.dir={sweep}"]
    done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    for seed in (0, 1):
        run_dir = sweep / "quickstart" / f"seed{seed}"
        assert read_json(run_dir / "summary.json")["frames"] == 192
        # 3 updates in segments 0-1 and 2: each segment's first batch is collected after its checkpoint
        assert [row["train/policy_lag"] for row in read_metrics(run_dir / "metrics.jsonl")] == [0, 1, 0]

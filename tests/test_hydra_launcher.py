"""``falcon-train -m hydra/launcher=joblib``: a sweep's jobs run in parallel worker processes (hydra-joblib-launcher)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from omegaconf import OmegaConf

pytest.importorskip("hydra_plugins.hydra_joblib_launcher")

TINY = [
    "model=tiny", "+model.overrides.hidden_size=16", "env.num_envs=4", "env.resolution=16", "env.max_steps=20",
    "+env.extra.num_scenes=1", "+env.extra.episodes_per_scene=4", "trainer.rollout_length=16",
    "trainer.total_frames=128", "trainer.checkpoint_every=2", "trainer.num_threads=1", "trainer.validation.episodes=0",
    "logger.progress_bar=false",
]


def test_two_tiny_jobs_through_the_joblib_launcher(tmp_path):
    sweep = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "falcon.cli.train", "-m", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2",
           "experiment=quickstart", "seed=0,1", *TINY, f"env.data_dir={tmp_path / 'data'}", f"hydra.sweep.dir={sweep}"]
    run = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=600, check=False)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "Joblib.Parallel(n_jobs=2" in run.stdout + run.stderr  # the launcher, not Hydra's sequential default
    launcher = OmegaConf.load(sweep / "multirun.yaml").hydra.launcher
    assert launcher._target_.endswith("JoblibLauncher") and launcher.n_jobs == 2
    for seed in (0, 1):
        summary = json.loads((sweep / "quickstart" / f"seed{seed}" / "summary.json").read_text())
        assert summary["seed"] == seed and summary["frames"] == 128
        assert (sweep / "quickstart" / f"seed{seed}" / "checkpoints" / "policy_final.pt").is_file()
    assert run.stdout.count("quickstart (seed ") == 2  # each job printed its end-of-run line

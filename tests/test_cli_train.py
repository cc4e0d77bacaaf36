"""Smoke runs of falcon-train on the real env with tiny overrides: both stages, every ablation, the report."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import torch

from falcon.trainer.checkpoint import load_policy_checkpoint

ABLATIONS = ("pointnav", "count", "pos", "traj", "scp", "spm", "falcon", "proximity")
TINY = [
    "model=tiny", "+model.overrides.hidden_size=16", "aux.hidden_size=8", "aux.num_heads=2",
    "env.num_envs=4", "env.resolution=16", "env.max_steps=20", "+env.extra.num_scenes=1", "+env.extra.episodes_per_scene=4",
    "trainer.rollout_length=16", "trainer.total_frames=192", "trainer.checkpoint_every=2", "trainer.num_threads=1",
    "trainer.validation.episodes=2", "trainer.validation.num_envs=2", "logger.progress_bar=false",
]


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("falcon-data")


def _train(cwd, data_dir, *overrides, flags=(), timeout=600):
    cmd = [sys.executable, "-m", "falcon.cli.train", *flags, *TINY, f"env.data_dir={data_dir}", *overrides]
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout)


def test_pretrain_then_every_ablation_then_the_report(tmp_path, data_dir):
    pre = _train(tmp_path, data_dir, "experiment=pointnav_pretrain", f"hydra.run.dir={tmp_path}/pre")
    assert pre.returncode == 0, pre.stderr[-3000:]
    assert "| policy |" in pre.stdout and "| random |" in pre.stdout  # the end-of-run table
    policy = tmp_path / "pre" / "checkpoints" / "policy_final.pt"
    assert not any(k.startswith("aux") for k in load_policy_checkpoint(policy)["network"])

    sweep = tmp_path / "sweep"
    experiments = ",".join(f"ablation/{a}" for a in ABLATIONS)
    run = _train(tmp_path, data_dir, f"experiment={experiments}", "seed=0", f"init_from={policy}",
                 f"hydra.sweep.dir={sweep}", "trainer.validation.episodes=0",  # (validation ran in the pretraining)
                 flags=["-m"])
    assert run.returncode == 0, run.stderr[-3000:]
    for name in ABLATIONS:
        run_dir = sweep / f"ablation_{name}" / "seed0"
        summary = json.loads((run_dir / "summary.json").read_text())
        assert summary["frames"] == 192 and summary["started_from"].startswith("init_from:")
        assert (run_dir / "checkpoints" / "policy_final.pt").is_file() and (run_dir / ".hydra" / "config.yaml").is_file()
    heads = torch.load(sweep / "ablation_falcon" / "seed0" / "checkpoints" / "full_000003.pt", weights_only=True)["aux_heads"]
    assert {k.split(".")[0] for k in heads} == {"count", "position", "trajectory"}

    report = subprocess.run([sys.executable, "-m", "falcon.cli.report", "ablation", str(sweep)],
                            capture_output=True, text=True, timeout=120)
    assert report.returncode == 0, report.stderr[-3000:]
    labels = [line.split("|")[1].strip() for line in report.stdout.strip().splitlines()[2:]]
    rows = ["PointNav", "+Count", "+Pos", "+Traj", "+SCP", "Count+Pos+Traj", "Falcon (all)", "Proximity-Aware"]
    assert labels == [f"{row} (training)" for row in rows]  # no validation: the last training episodes
    assert (sweep / "ablation_spl_curve.png").stat().st_size > 1000


def test_bad_config_exits_2_with_one_line(tmp_path, data_dir):
    bad = _train(tmp_path, data_dir, "experiment=quickstart", "model.variant=resnet9000", f"hydra.run.dir={tmp_path}/bad")
    assert bad.returncode == 2
    lines = [line for line in bad.stderr.strip().splitlines() if line.strip()]
    assert lines[-1].startswith("falcon-train: error:") and "model.variant" in lines[-1] and "falcon_mini" in lines[-1]
    assert "Traceback" not in bad.stderr


def test_help_without_an_experiment_lists_the_experiments_and_groups(tmp_path):
    out = subprocess.run([sys.executable, "-m", "falcon.cli.train", "--help"], cwd=tmp_path, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    for name in ("quickstart", "pointnav_pretrain", "ablation/falcon", "ablation/proximity", "model: falcon | falcon_mini | tiny"):
        assert name in out.stdout
    assert "Traceback" not in out.stderr

"""falcon-train -m repro=table2 at toy scale: each run leaves its result folder, a finished run is skipped."""

from __future__ import annotations

import gzip
import json
import subprocess
import sys

import pytest

from falcon.cli.train_export import CURVE_FILE, DONE_FILE, RUN_FILE

TOY = [
    "+model.overrides.hidden_size=16", "aux.hidden_size=8", "aux.num_heads=2",
    "env.num_envs=4", "env.resolution=16", "env.max_steps=20", "+env.extra.num_scenes=1", "+env.extra.episodes_per_scene=4",
    "trainer.rollout_length=16", "trainer.total_frames=128", "trainer.checkpoint_every=1", "logger.progress_bar=false",
    "export.curve_episodes=2", "export.num_envs=2",
    "+export.env={max_steps: 20, extra: {num_scenes: 1, episodes_per_scene: 3, include_castle: false}}",
    "hydra.launcher.n_jobs=1",
    "init_from=null",  # (the sweep names the shipped start at 64², which the toy network cannot load)
]
ROWS = ("ablation/pointnav", "ablation/falcon")


def _sweep(tmp_path, data_dir, *extra):
    cmd = [sys.executable, "-m", "falcon.cli.train", "-m", "repro=table2", f"experiment={','.join(ROWS)}", "seed=1",
           *TOY, f"env.data_dir={data_dir}", f"hydra.sweep.dir={tmp_path / 'runs'}",
           f"export.dir={tmp_path / 'results'}/${{name}}/seed${{seed}}", *extra]
    return subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=900)


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("falcon-data")


def test_sweep_exports_each_run_and_skips_finished_ones(tmp_path, data_dir):
    first = _sweep(tmp_path, data_dir)
    assert first.returncode == 0, first.stderr[-3000:]
    for name in ("ablation_pointnav", "ablation_falcon"):
        out = tmp_path / "results" / name / "seed1"
        done = json.loads((out / DONE_FILE).read_text())
        assert {"config.yaml", "summary.json", "metrics.jsonl.gz", RUN_FILE, CURVE_FILE, "policy_final.pt"} <= set(done["files"])
        info = json.loads((out / RUN_FILE).read_text())
        assert info["name"] == name and info["seed"] == 1 and info["frames"] == 128 and info["policy_copied"]
        assert "tiny" in (out / "config.yaml").read_text()  # the repro config's model
        curve = [json.loads(line) for line in (out / CURVE_FILE).read_text().splitlines()]
        assert [row["update"] for row in curve] == [1, 2]  # a saved policy after each update (no start: the toy model has none)
        assert all(row["episodes"] == 2 and 0.0 <= row["success"] <= 1.0 for row in curve)
        for folder in ("social-proc-home_test", "social-proc-hall_test"):
            summary = json.loads((out / "eval" / folder / "summary.json").read_text())
            assert summary["meta"]["num_episodes"] == 3 and summary["meta"]["humans"] is True
            assert summary["meta"]["actions"] == "sampled"
            records = gzip.decompress((out / "eval" / folder / "episodes.jsonl.gz").read_bytes()).decode().splitlines()
            assert len(records) == 3 and "reward_pointnav" in json.loads(records[0])
        assert not (out / "curve").exists()  # the per-checkpoint evaluations are folded into curve.jsonl
        assert gzip.decompress((out / "metrics.jsonl.gz").read_bytes()).count(b"\n") == 2

    stamp = (tmp_path / "results" / "ablation_falcon" / "seed1" / DONE_FILE).stat().st_mtime_ns
    (tmp_path / "results" / "ablation_pointnav" / "seed1" / DONE_FILE).unlink()  # as if it died while exporting
    again = _sweep(tmp_path, data_dir)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "ablation_falcon (seed 1) is finished" in again.stdout and "skipped" in again.stdout
    assert (tmp_path / "results" / "ablation_falcon" / "seed1" / DONE_FILE).stat().st_mtime_ns == stamp
    assert (tmp_path / "results" / "ablation_pointnav" / "seed1" / DONE_FILE).is_file()  # resumed and exported again
    rows = gzip.decompress((tmp_path / "results" / "ablation_pointnav" / "seed1" / "metrics.jsonl.gz").read_bytes())
    assert rows.count(b"\n") == 2  # resumed at its end: no update trained twice


def test_bad_export_values_exit_2_with_one_line(tmp_path, data_dir):
    bad = _sweep(tmp_path, data_dir, "export.evaluate=[social-proc-home/dev]")
    assert bad.returncode == 2
    last = bad.stderr.strip().splitlines()[-1]
    assert last.startswith("falcon-train: error:") and "export.evaluate" in last and "train | val | test" in last
    assert not (tmp_path / "runs").exists()


def test_every_evaluation_runs_at_the_runs_resolution(tmp_path, monkeypatch):
    """A shipped start's file carries no env hints: the curve's frame-0 point must still render the run's depth size."""
    import falcon.cli.eval as eval_cli
    from falcon.cli.train_export import _score
    from falcon.trainer.config import TrainConfig

    cfg = TrainConfig(name="x")
    cfg.env.resolution, cfg.env.renderer_threads = 64, 1
    seen = []
    monkeypatch.setattr(eval_cli, "run", lambda parsed, argv: seen.append((parsed, argv)) or {"meta": {}})
    _score("falcon/pretrained/tiny-64.pt", "social-proc-home", "val", tmp_path / "out", cfg, 5)
    parsed, argv = seen[0]
    assert parsed.env == {"resolution": 64, "renderer_threads": 1} and parsed.max_episodes == 5

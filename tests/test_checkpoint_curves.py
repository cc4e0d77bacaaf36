"""Learning curves from saved policies: each checkpoint's frames and training seconds, and the figure."""

from __future__ import annotations

import json

import pytest

from falcon.errors import FalconInputError
from falcon.reporting.checkpoint_curves import plot_curves, run_checkpoints, write_curves


def fake_run(folder, fps=(100.0, 200.0, 400.0, 400.0)):
    """4 updates of 1000 frames at the given frames/s; policies saved after updates 2 and 4 (and one stray file)."""
    (folder / "checkpoints").mkdir(parents=True)
    rows = [{"update": k + 1, "frames": 1000 * (k + 1), "fps/total": f} for k, f in enumerate(fps)]
    (folder / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    for name in ("policy_000002.pt", "policy_000004.pt", "policy_final.pt", "policy_000009.pt"):
        (folder / "checkpoints" / name).write_bytes(b"x")
    return folder


def test_each_saved_policy_gets_its_frames_and_the_run_s_own_training_seconds(tmp_path):
    saved = run_checkpoints(fake_run(tmp_path / "run"))
    assert [(s.path.name, s.update, s.frames) for s in saved] == [("policy_000002.pt", 2, 2000),
                                                                 ("policy_000004.pt", 4, 4000)]
    assert [s.wall_seconds for s in saved] == pytest.approx([10.0 + 5.0, 15.0 + 2.5 + 2.5])
    with pytest.raises(FalconInputError, match="no metrics.jsonl"):
        run_checkpoints(tmp_path)


def test_the_figure_is_a_png_with_one_line_per_run(tmp_path):
    a = run_checkpoints(fake_run(tmp_path / "a"))
    b = run_checkpoints(fake_run(tmp_path / "b", fps=(50.0,) * 4))
    series = {"DAgger": [(s, {"success": 0.5 + 0.1 * k, "spl": 0.4}) for k, s in enumerate(a)],
              "PPO": [(s, {"success": 0.1, "spl": 0.05}) for s in b]}
    data = plot_curves(series, "test")
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert plot_curves({"DAgger": series["DAgger"]}, "test") != data  # the second run is drawn
    path = write_curves(tmp_path / "figs" / "curves.png", series, "test")
    assert path.read_bytes()[:4] == b"\x89PNG"

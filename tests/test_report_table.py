"""``falcon-report table`` (Table I layout) and ``falcon-report plots`` on hand-made evaluation runs."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from falcon.cli.report import main as report_main
from falcon.errors import FalconInputError
from falcon.evaluation.summary import summarize
from falcon.reporting.table import aggregate, load_run_scores, to_csv, to_markdown
from falcon.runfiles import write_episodes, write_json, write_trajectories


def fake_run(folder, method, dataset, seed, successes, humans=None, track=False, actions=None):
    """A falcon-eval run folder whose episodes have the given success flags (a learned policy's when ``actions``)."""
    humans = humans or [k % 3 for k in range(len(successes))]
    records = [{"episode_index": k, "episode_id": str(k), "success": float(s), "spl": 0.8 * s, "stl": 0.5 * s,
                "psc": 0.9, "h_coll": float(1 - s), "path_length": 5.0, "num_steps": 40, "human_count": h,
                "end": "success" if s else "human_collision"} for k, (s, h) in enumerate(zip(successes, humans))]
    write_episodes(folder / "episodes.jsonl", records)
    kind = {"kind": "checkpoint", "actions": actions} if actions else {}
    write_json(folder / "summary.json", summarize(records, {"method": method, "dataset": dataset, "split": "test",
                                                            "seed": seed, **kind}))
    if track:
        t = np.arange(20) * 0.25
        robot = np.stack([1.0 + t, np.full(20, 2.0), np.zeros(20)], -1)
        humans_xy = np.stack([6.0 - t, np.full(20, 2.6)], -1)[:, None, :]
        write_trajectories(folder / "trajectories.npz", {0: {
            "robot": robot, "humans": humans_xy, "human_mask": np.ones((20, 1), bool), "goal": np.array([6.0, 2.0]),
            "map": np.ones((80, 160), bool), "map_origin": np.zeros(2), "map_cell": np.float64(0.05)}})
    return folder


@pytest.fixture
def results(tmp_path):
    root = tmp_path / "runs"
    for seed, (a, o, f) in enumerate([([1, 1, 0, 0], [1, 0, 0, 0], [1, 1, 1, 0]), ([1, 0, 0, 0], [1, 0, 0, 0], [1, 1, 1, 1])]):
        fake_run(root / f"falcon_home_s{seed}", "Falcon", "social-proc-home", seed, f, track=seed == 0, actions="sampled")
        fake_run(root / f"orca_home_s{seed}", "ORCA", "social-proc-home", seed, o)
        fake_run(root / f"astar_home_s{seed}", "A*", "social-proc-home", seed, a)
    fake_run(root / "astar_hall_s0", "A*", "social-proc-hall", 0, [1, 0])
    (root / "train_run").mkdir()
    (root / "train_run" / "summary.json").write_text('{"validation": {}}')  # a training summary: skipped
    return root


def test_table_i_layout_blocks_rows_and_std_over_seeds(results):
    table = aggregate(load_run_scores([results]))
    assert list(table) == [("social-proc-home", "test"), ("social-proc-hall", "test")]
    home = table[("social-proc-home", "test")]
    assert list(home) == ["A*", "ORCA", "Falcon"]  # baselines first, then in the order found
    suc = home["A*"]["success"]
    assert (suc.mean, suc.seeds, suc.episodes) == (37.5, 2, 8)
    assert suc.std == pytest.approx(np.std([50.0, 25.0], ddof=1))
    assert home["ORCA"]["success"].std == 0.0
    md = to_markdown(table)
    assert "### social-proc-home / test" in md and "### social-proc-hall / test (zero-shot)" in md
    assert "| A* | 37.50 ± 17.68 | 30.00 ± 14.14 | 18.75 ± 8.84 | 90.00 ± 0.00 | 62.50 ± 17.68 | 2 | 8 | oracle |" in md
    assert "| Falcon | 87.50 ± 17.68 |" in md and md.split("| Falcon |")[1].splitlines()[0].endswith("| sampled |")
    rows = list(csv.DictReader(io.StringIO(to_csv(table))))
    assert [(r["dataset"], r["method"]) for r in rows] == [
        ("social-proc-home", "A*"), ("social-proc-home", "ORCA"), ("social-proc-home", "Falcon"), ("social-proc-hall", "A*")]
    assert float(rows[2]["success_mean"]) == pytest.approx(87.5) and rows[2]["actions"] == "sampled"


def test_one_method_evaluated_with_two_conventions_is_refused_and_old_summaries_read_as_argmax(results, tmp_path):
    fake_run(results / "falcon_home_s2", "Falcon", "social-proc-home", 2, [1, 0], actions="argmax")
    with pytest.raises(FalconInputError, match=r"Falcon on social-proc-home/test mixes runs evaluated with \['argmax', "
                                               r"'sampled'\] actions"):
        aggregate(load_run_scores([results]))
    old = fake_run(tmp_path / "old", "PointNav", "social-proc-home", 0, [1])
    summary = (old / "summary.json").read_text().replace('"seed": 0', '"seed": 0, "kind": "checkpoint"')
    (old / "summary.json").write_text(summary)  # written before falcon-eval recorded actions=: it took the argmax
    assert load_run_scores([old])[0].actions == "argmax"


def test_cli_writes_markdown_and_csv(results, tmp_path, capsys):
    out = tmp_path / "report"
    assert report_main(["table", str(results), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| Method | Suc | SPL | STL | PSC | H-Coll | seeds | episodes | actions |" in printed
    assert (out / "table_i.md").read_text().strip() == printed.strip()
    assert (out / "table_i.csv").read_text().startswith("dataset,split,method,seeds,episodes,actions,success_mean")


def test_bad_results_are_one_clear_error(results, tmp_path, capsys):
    with pytest.raises(FalconInputError, match="two runs of A"):
        aggregate(load_run_scores([results, results / "astar_home_s0"]))
    (tmp_path / "empty").mkdir()
    assert report_main(["table", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("falcon-report table: error:") and "summary.json" in err and "\n" not in err
    assert report_main(["table", str(tmp_path / "nowhere")]) == 2


def test_plots_are_written_as_png(results, tmp_path):
    out = tmp_path / "figs"
    assert report_main(["plots", str(results), "--out", str(out)]) == 0
    for name in ("metric_bars.png", "success_vs_humans.png", "encounters.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary files left

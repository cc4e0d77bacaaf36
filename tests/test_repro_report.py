"""falcon-report repro: Tables I-II over training seeds with bootstrap intervals, curves, SCP terms, RESULTS.md block."""

from __future__ import annotations

import gzip
import json

import numpy as np
import pytest

from falcon.cli.report import main
from falcon.reporting.repro import BEGIN, END, cell, load_results, render, seeing_table

N = 40  # episodes per test set


def _eval(folder, success, method="x", actions="sampled", reward=(5.0, 0.01, 0.02, 0.001)):
    folder.mkdir(parents=True)
    recs = [{"episode_index": i, "success": float(s), "spl": 0.8 * s, "stl": 0.5 * s, "psc": 0.9, "h_coll": 0.0,
             **{f"reward_{t}": v for t, v in zip(("pointnav", "collision", "proximity", "trajectory"), reward)}}
            for i, s in enumerate(success)]
    (folder / "episodes.jsonl.gz").write_bytes(gzip.compress("".join(json.dumps(r) + "\n" for r in recs).encode()))
    (folder / "summary.json").write_text(json.dumps({"meta": {"method": method, "dataset": "d", "split": "test",
                                                              "seed": 0, "actions": actions}, "metrics": {}}))


def _run(root, name, seed, rate, label=None, table_row=None, done=True):
    folder = root / "table2" / name / f"seed{seed}"
    rng = np.random.default_rng(seed)
    for dataset in ("social-proc-home_test", "social-proc-hall_test"):
        _eval(folder / "eval" / dataset, rng.random(N) < rate)
    (folder / "run.json").write_text(json.dumps({"name": name, "seed": seed, "frames": 1000, "label": label,
                                                 "table_row": table_row}))
    (folder / "curve.jsonl").write_text("".join(json.dumps({"frames": f, "success": rate * f / 1000, "h_coll": 0.1,
                                                            "episodes": 5}) + "\n" for f in (0, 500, 1000)))
    if done:
        (folder / "done.json").write_text("{}")


@pytest.fixture
def results(tmp_path):
    root = tmp_path / "results"
    for seed in (1, 2, 3):
        _run(root, "ablation_pointnav", seed, 0.3)
        _run(root, "ablation_falcon", seed, 0.6)
    _run(root, "ablation_traj", 1, 0.5, done=False)  # unfinished: not counted
    for policy in ("astar", "orca"):
        for dataset in ("social-proc-home_test", "social-proc-hall_test"):
            _eval(root / "baselines" / policy / dataset, np.arange(N) % 2 == 0, actions="oracle")
    return root


def test_cell_is_mean_seed_std_and_an_interval_over_episodes():
    values = np.array([[1.0, 0.0] * 50, [1.0, 1.0] * 50])  # seed means 0.5 and 1.0
    mean, std, lo, hi = cell(values, np.random.default_rng(0))
    assert mean == pytest.approx(0.75) and std == pytest.approx(np.std([0.5, 1.0], ddof=1))
    assert lo < mean < hi and hi - lo < 0.2
    assert cell(np.ones((1, 30)), np.random.default_rng(0)) == (1.0, 0.0, 1.0, 1.0)


def test_tables_rows_order_and_finished_runs_only(results):
    rows = load_results(results)
    assert set(rows) == {"ablation_pointnav", "ablation_falcon", "A*", "ORCA"}
    block = render(rows)
    table1 = block.split("#### Table I, social-proc-home/test")[1].split("####")[0]
    labels = [line.split("|")[1].strip() for line in table1.strip().splitlines()[2:]]
    assert labels == ["A*", "ORCA", "PointNav", "Falcon (all)"]  # Table I's order, Proximity-Aware absent
    assert "| A* | 50.0 [" in table1 and "| oracle | 40 |" in table1
    falcon = next(line for line in table1.splitlines() if line.startswith("| Falcon"))
    assert " ± " in falcon and falcon.endswith("| 3 | 40 |")
    table2 = block.split("#### Table II, social-proc-home/test")[1].split("####")[0]
    assert [line.split("|")[1].strip() for line in table2.strip().splitlines()[2:]] == ["PointNav", "Falcon (all)"]
    assert "#### The SCP terms" in block and "| A* | 5.000 | 0.0100 | 0.0200 | 0.0010 | 0.62 % |" in block


def test_write_replaces_the_block_and_draws_the_curves(results, tmp_path):
    target = tmp_path / "RESULTS.md"
    target.write_text(f"# Results\n\nprose before\n\n{BEGIN}\nold\n{END}\n\nprose after\n")
    png = tmp_path / "curves.png"
    assert main(["repro", str(results), "--write", str(target), "--png", str(png)]) == 0
    text = target.read_text()
    assert "prose before" in text and "prose after" in text and "old" not in text and "#### Table II" in text
    assert png.stat().st_size > 5000
    # written twice: the same file (the block is replaced, not appended)
    assert main(["repro", str(results), "--write", str(target), "--png", str(png)]) == 0
    assert target.read_text() == text


def test_bad_inputs_are_one_line(results, tmp_path, capsys):
    assert main(["repro", str(tmp_path / "nowhere")]) == 2
    no_marker = tmp_path / "plain.md"
    no_marker.write_text("# nothing to replace\n")
    assert main(["repro", str(results), "--write", str(no_marker), "--png", str(tmp_path / "c.png")]) == 2
    assert "repro:begin" in capsys.readouterr().err
    broken = results / "table2" / "ablation_falcon" / "seed2" / "eval" / "social-proc-home_test" / "episodes.jsonl.gz"
    broken.write_bytes(gzip.compress(b'{"episode_index": 0}\n'))  # a seed that played other episodes
    assert main(["repro", str(results)]) == 2
    assert "different episodes" in capsys.readouterr().err


def test_table_ii_without_finished_runs_lists_no_method(tmp_path):
    root = tmp_path / "results"
    for dataset in ("social-proc-home_test", "social-proc-hall_test"):
        _eval(root / "baselines" / "astar" / dataset, np.arange(N) % 2 == 0, actions="oracle")
    block = render(load_results(root))
    table2 = block.split("#### Table II, social-proc-home/test")[1].split("####")[0].strip().splitlines()
    assert len(table2) == 2  # the header only: A* is Table I's, not a Table II row


def _oracle(folder, h_coll, ids=None):
    folder.mkdir(parents=True)
    ids = range(len(h_coll)) if ids is None else ids
    recs = [{"episode_index": i, "success": 1.0 - c, "spl": 0.5, "stl": 0.5, "psc": 0.9, "h_coll": float(c)}
            for i, c in zip(ids, h_coll)]
    (folder / "episodes.jsonl.gz").write_bytes(gzip.compress("".join(json.dumps(r) + "\n" for r in recs).encode()))
    (folder / "summary.json").write_text(json.dumps({"meta": {"actions": "oracle"}, "metrics": {}}))


def test_humans_who_see_the_robot_are_compared_with_blind_ones_on_the_same_episodes(tmp_path):
    root = tmp_path / "results"
    dataset = "social-proc-home_test"
    _oracle(root / "baselines" / "astar" / dataset, np.arange(N) % 2 == 0)  # 50 % collide
    _oracle(root / "baselines" / "astar_humans_see_robot" / dataset, np.arange(N) % 4 == 0)  # 25 %, a subset
    rows = load_results(root)
    text = seeing_table(rows, dataset)
    blind, seeing, diff = [line for line in text.splitlines() if line.startswith("| A* |")]
    assert "blind" in blind and "| 50.0 [" in blind and "see the robot" in seeing and "| 25.0 [" in seeing
    h_coll = diff.split("|")[-3].strip()  # the paired difference's H-Coll cell (before the empty episodes cell)
    assert h_coll.startswith("-25.0 [") and float(h_coll.split("[")[1].split(",")[1].rstrip("]")) < 0
    assert "Humans who see the robot" in render(rows)
    assert seeing_table(rows, "social-proc-hall_test") == ""  # nothing scored there
    _oracle(root / "baselines" / "orca" / dataset, np.zeros(N))
    _oracle(root / "baselines" / "orca_humans_see_robot" / dataset, np.zeros(N), ids=range(1, N + 1))
    with pytest.raises(Exception, match="different episodes"):
        seeing_table(load_results(root), dataset)

"""Run files (falcon/runfiles.py): strict JSON with NaN as null, readers that take null, formats declared once."""

from __future__ import annotations

import ast
import json
import math
from pathlib import Path

import pytest

from falcon.cli.report import main as report_main
from falcon.cli.train import format_summary as train_summary_table
from falcon.errors import FalconInputError
from falcon.evaluation.files import write_results
from falcon.evaluation.summary import format_summary, summarize
from falcon.reporting.ablation import load_run
from falcon.reporting.table import load_run_scores
from falcon.runfiles import (EPISODE_METRICS, SUMMARY_FILE, dumps, number, read_eval_summary, read_json,
                             read_metrics, training_seconds, truncate_metrics)
from falcon.trainer.loggers import RunLogger

PACKAGE = Path(__file__).resolve().parents[1] / "falcon"


def strict_loads(text: str):
    """``json.loads`` that refuses the NaN / Infinity tokens (RFC 8259 has none)."""
    def refuse(token):
        raise ValueError(f"non-standard JSON token {token}")

    return json.loads(text, parse_constant=refuse)


def _record(k: int, spl: float) -> dict:
    return {m: 1.0 for m in EPISODE_METRICS} | {"episode_index": k, "human_count": 0, "spl": spl}


def test_the_strict_parser_refuses_what_json_dumps_writes_by_default():
    with pytest.raises(ValueError, match="NaN"):
        strict_loads(json.dumps({"x": float("nan")}))
    assert strict_loads(dumps({"x": float("nan"), "y": [float("inf"), -float("inf"), 1.5]})) == {"x": None,
                                                                                               "y": [None, None, 1.5]}


def test_an_evaluation_with_nan_writes_strict_json_that_the_readers_take(tmp_path):
    records = [_record(0, float("nan")), _record(1, 0.5)]
    summary = summarize(records, {"method": "A*", "dataset": "home", "split": "test", "seed": 0})
    assert math.isnan(summary["metrics"]["spl"]["mean"])
    write_results(tmp_path, records, summary)
    lines = (tmp_path / "episodes.jsonl").read_text().splitlines()
    assert strict_loads(lines[0])["spl"] is None and strict_loads(lines[1])["spl"] == 0.5
    on_disk = strict_loads((tmp_path / SUMMARY_FILE).read_text())
    assert on_disk["metrics"]["spl"]["mean"] is None and on_disk["metrics"]["success"]["mean"] == 1.0
    back = read_eval_summary(tmp_path)
    assert "nan ± nan" in format_summary(back)  # the null reads back as a missing number, not a crash
    (score,) = load_run_scores([tmp_path])
    assert math.isnan(score.metrics["spl"]) and score.metrics["success"] == 1.0
    assert report_main(["table", str(tmp_path), "--out", str(tmp_path / "report")]) == 0


def test_a_training_run_with_nan_writes_strict_json_and_ablation_reads_it(tmp_path):
    logger = RunLogger(tmp_path, "csv", exp_name="t")
    logger.log({"episode/spl": float("nan"), "train/grad_norm": float("inf"), "episode/success": 0.5}, update=1,
               frames=8)
    logger.write_summary({"name": "ablation_falcon", "seed": 0, "fps": float("nan"),
                          "validation": {"policy": {"success": 0.5, "spl": float("nan")}}})
    logger.close()
    (row,) = [strict_loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert row == {"update": 1, "frames": 8, "episode/spl": None, "train/grad_norm": None, "episode/success": 0.5}
    summary = strict_loads((tmp_path / SUMMARY_FILE).read_text())
    assert summary["fps"] is None and summary["validation"]["policy"]["spl"] is None
    run = load_run(tmp_path)
    assert run.metrics["success"] == 0.5 and math.isnan(run.metrics["spl"])
    table = train_summary_table({"name": "x", "seed": 0, "updates": 1, "frames": 8, "fps": 1.0, "started_from": "scratch",
                                 "validation": {"policy": {"success": 0.5, "spl": number(None)}}})
    assert "| policy | - | 50.0 | nan |" in table


def test_truncating_metrics_keeps_strict_rows_up_to_the_update(tmp_path):
    path = tmp_path / "metrics.jsonl"
    path.write_text('{"update": 1, "x": NaN}\n{"update": 2, "x": 1.0}\n{"update": 3, "x": 2.0}\n')  # an old file
    truncate_metrics(path, 2)
    assert [strict_loads(line) for line in path.read_text().splitlines()] == [{"update": 1, "x": None},
                                                                           {"update": 2, "x": 1.0}]
    assert read_metrics(path)[0]["x"] is None


def test_a_summary_that_is_not_json_is_one_input_error(tmp_path):
    bad = tmp_path / SUMMARY_FILE
    bad.write_text("{not json")
    with pytest.raises(FalconInputError, match="not valid JSON") as err:
        read_json(bad)
    assert str(bad) in str(err.value)


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return {n for n in names if n.startswith("falcon")}


def test_runfiles_imports_only_the_metric_names_keys_atomic_writes_and_errors():
    assert _imports(PACKAGE / "runfiles.py") == {"falcon.sim.metrics", "falcon.atomic", "falcon.errors"}


def test_file_names_and_table_columns_are_declared_in_runfiles_only():
    declared: dict[str, list[str]] = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            values = []
            if isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant):
                values = [node.value.value]
            elif isinstance(node, ast.Constant) and node.value == "H-Coll":
                values = ["H-Coll"]
            for v in values:
                if v in ("metrics.jsonl", "summary.json", "episodes.jsonl", "trajectories.npz", "H-Coll"):
                    declared.setdefault(v, []).append(str(path.relative_to(PACKAGE)))
    assert declared == {v: ["runfiles.py"] for v in ("metrics.jsonl", "summary.json", "episodes.jsonl",
                                                     "trajectories.npz", "H-Coll")}


def test_module_examples_run():
    import doctest

    import falcon.evaluation.summary
    import falcon.runfiles

    for module in (falcon.runfiles, falcon.evaluation.summary):
        result = doctest.testmod(module)
        assert result.attempted > 0 and result.failed == 0, module.__name__


def test_training_seconds_sums_each_updates_frames_over_its_rate():
    rows = [{"update": 1, "frames": 100, "fps/total": 50.0}, {"update": 2, "frames": 300, "fps/total": 100.0},
            {"update": 3, "frames": 400}, {"update": 4, "frames": 600, "fps/total": 0.0},
            {"update": 5, "frames": 700, "fps/total": 10.0}]
    assert training_seconds(rows) == pytest.approx([2.0, 4.0, 4.0, 4.0, 14.0])  # a row without a rate adds nothing
    assert training_seconds([]) == []

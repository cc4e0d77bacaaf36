"""``falcon-eval out=...``: checked for writing before any work; a failed write is one line, exit 2."""

from __future__ import annotations

import errno
import os
import re

import pytest

import falcon.envs.make_env
import falcon.evaluation.files
from falcon.cli.eval import main

TINY = ["env.extra.num_scenes=1", "env.extra.episodes_per_scene=2", "env.resolution=16", "num_envs=2",
        "progress=false"]


def one_line_error(capsys) -> str:
    # (a first dataset build shows its progress bar on stderr: not part of the error)
    err = [line for line in capsys.readouterr().err.strip().splitlines() if not re.search(r"\d+%\|", line)]
    assert len(err) == 1 and err[0].startswith("falcon-eval: error:"), err
    return err[0]


@pytest.fixture
def no_work(monkeypatch):
    """Fail the test if the evaluation starts building its env."""
    def make_env(*args, **kwargs):
        raise AssertionError("the evaluation started before out= was checked")

    monkeypatch.setattr(falcon.envs.make_env, "make_env", make_env)


def test_an_out_under_a_file_fails_before_any_work(tmp_path, capsys, no_work):
    (tmp_path / "passwd").write_text("root:x:0:0\n")
    out = tmp_path / "passwd" / "x"
    assert main(["policy=astar", f"out={out}", *TINY]) == 2
    line = one_line_error(capsys)
    assert str(out) in line and "field 'out'" in line and "Not a directory" in line


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes in read-only folders")
def test_a_read_only_out_fails_before_any_work(tmp_path, capsys, no_work):
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    try:
        assert main(["policy=astar", f"out={locked / 'run'}", *TINY]) == 2
        assert "Permission denied" in one_line_error(capsys)
    finally:
        locked.chmod(0o700)


def test_a_run_that_fails_leaves_no_out_folder_behind(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["policy=astar", "dataset=social-proc-nowhere", f"env.data_dir={tmp_path / 'data'}", *TINY]) == 2
    assert "social-proc-nowhere" in one_line_error(capsys)
    assert not (tmp_path / "outputs").exists()
    out = tmp_path / "deep" / "er" / "run"
    assert main(["policy=astar", "dataset=social-proc-nowhere", f"out={out}", *TINY]) == 2
    one_line_error(capsys)
    assert not (tmp_path / "deep").exists()


def test_a_full_disk_at_the_end_is_one_line_and_keeps_the_table(tmp_path, capsys, monkeypatch):
    def write_results(out, *args, **kwargs):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(out / "episodes.jsonl"))

    monkeypatch.setattr(falcon.evaluation.files, "write_results", write_results)
    out = tmp_path / "astar"
    assert main(["policy=astar", f"env.data_dir={tmp_path / 'data'}", f"out={out}", *TINY]) == 2
    captured = capsys.readouterr()
    err = [line for line in captured.err.strip().splitlines() if not re.search(r"\d+%\|", line)]
    assert len(err) == 1 and err[0].startswith("falcon-eval: error:") and "Traceback" not in captured.err, err
    assert "No space left on device" in err[0] and "episodes.jsonl" in err[0]
    assert "| Suc | SPL |" in captured.out  # the numbers are not lost

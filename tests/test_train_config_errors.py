"""``falcon-train`` config errors (unknown key/choice, wrong type, missing ``???``): one line, exit 2, no run folder."""

from __future__ import annotations

import subprocess
import sys

import pytest

from falcon.cli.hydra_errors import check_command_line
from falcon.cli.train import CONF_PACKAGE
from falcon.errors import FalconInputError
from falcon.trainer.config import register_configs


@pytest.fixture(autouse=True, scope="module")
def schema():
    register_configs()


def error_of(*argv: str) -> str:
    with pytest.raises(FalconInputError) as info:
        check_command_line(list(argv), CONF_PACKAGE)
    message = str(info.value)
    assert "\n" not in message
    return message


def test_an_unknown_key_names_the_key_a_close_match_and_the_valid_keys():
    message = error_of("experiment=quickstart", "trainer.lrr=1")
    assert "field 'trainer.lrr': unknown key (did you mean trainer.lr?)" in message
    assert "keys of trainer: total_frames, rollout_length" in message
    message = error_of("experiment=quickstart", "env.extra.zz=1")  # an open dict: '+' adds a key
    assert "keys of env.extra" in message and "+env.extra.zz=VALUE" in message


def test_an_unknown_group_choice_lists_the_options():
    message = error_of("experiment=quickstart", "model=falcon_mni")
    assert "field 'model': unknown choice 'falcon_mni' (did you mean model=falcon_mini?)" in message
    assert "available: falcon | falcon_mini | tiny" in message
    message = error_of("experiment=ablation/falcn")  # options of sub-groups too
    assert "ablation/falcon" in message and "quickstart" in message


def test_a_value_of_the_wrong_type_names_the_accepted_type():
    message = error_of("experiment=quickstart", "trainer.lr=abc")
    assert "field 'trainer.lr'" in message and "'abc'" in message and "accepted: a number" in message
    assert "accepted: an integer or null" in error_of("experiment=quickstart", "trainer.num_threads=x")


def test_a_missing_choice_lists_the_experiments():
    message = error_of("trainer.lr=0.001")
    assert "field 'experiment': must be chosen" in message and "quickstart" in message and "ablation/spm" in message


def test_an_impossible_value_is_caught_before_the_run():
    assert "accepted: an integer >= 1" in error_of("experiment=quickstart", "trainer.total_frames=0")


def test_each_choice_of_a_sweep_is_checked():
    assert "trainer.lrr" in error_of("-m", "experiment=quickstart", "seed=0,1", "trainer.lrr=1")
    assert "unknown choice 'nope'" in error_of("-m", "experiment=quickstart,nope", "seed=0,1")
    assert "'trainer.lr=abc'" in error_of("-m", "experiment=quickstart", "trainer.lr=0.1,abc")
    assert "with -m" in error_of("experiment=quickstart", "seed=0,1")  # a comma without -m


def test_good_command_lines_and_hydra_flags_pass():
    check_command_line(["experiment=quickstart", "trainer.lr=0.001", "+env.extra.num_scenes=1"], CONF_PACKAGE)
    check_command_line(["-m", "experiment=ablation/pointnav,ablation/falcon", "seed=0,1,2"], CONF_PACKAGE)
    check_command_line(["experiment=quickstart", "trainer.total_frames=0", "--cfg", "job"], CONF_PACKAGE)  # prints only
    check_command_line(["--help", "trainer.lrr=1"], CONF_PACKAGE)  # Hydra's help: left to Hydra
    pytest.importorskip("hydra_plugins.hydra_joblib_launcher")
    check_command_line(["-m", "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "experiment=quickstart", "seed=0,1"],
                       CONF_PACKAGE)


def test_a_run_folder_that_cannot_be_made_is_refused_and_the_probe_leaves_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "file").write_text("")
    message = error_of("experiment=quickstart", f"hydra.run.dir={tmp_path}/file/x")
    assert "field 'hydra.run.dir'" in message and "Not a directory" in message
    assert "field 'hydra.sweep.dir'" in error_of("-m", "experiment=quickstart", "seed=0,1",
                                                 f"hydra.sweep.dir={tmp_path}/file/x")
    check_command_line(["experiment=quickstart"], CONF_PACKAGE)  # outputs/quickstart/<now>: probed, not kept
    assert [p.name for p in tmp_path.iterdir()] == ["file"]


@pytest.mark.parametrize("argv", [["experiment=quickstart", "trainer.lrr=1"],
                                  ["-m", "experiment=quickstart", "seed=0,1", "trainer.lrr=1"],
                                  ["experiment=quickstart", "trainer.total_frames=0"]])
def test_the_cli_exits_2_with_one_line_and_leaves_no_run_folder(tmp_path, argv):
    run = subprocess.run([sys.executable, "-m", "falcon.cli.train", *argv], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300)
    lines = [line for line in run.stderr.splitlines() if line.strip()]
    assert run.returncode == 2 and len(lines) == 1 and lines[0].startswith("falcon-train: error: "), run.stderr
    assert list(tmp_path.iterdir()) == []  # no outputs/ or multirun/ folder

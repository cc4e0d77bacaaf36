"""``falcon-eval`` end to end on a tiny built-in dataset, and its one-line errors (exit 2)."""

from __future__ import annotations

import json
import re

import pytest
import torch

from falcon.cli.eval import EvalCliConfig, env_config, main
from falcon.envs.make_env import make_env
from falcon.modules.actor_critic import build_policy
from falcon.checkpoints import save_policy_checkpoint

TINY = ["env.extra.num_scenes=1", "env.extra.episodes_per_scene=3", "env.resolution=16", "num_envs=2",
        "progress=false"]


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("falcon-data")


def one_line_error(capsys) -> str:
    # (a first dataset build shows its progress bar on stderr: not part of the error)
    err = [line for line in capsys.readouterr().err.strip().splitlines() if not re.search(r"\d+%\|", line)]
    assert len(err) == 1 and err[0].startswith("falcon-eval: error:"), err
    return err[0]


def test_astar_on_a_tiny_split_writes_episodes_summary_and_tracks(data_dir, tmp_path, capsys):
    out = tmp_path / "astar"
    argv = ["policy=astar", "dataset=social-proc-home", "split=test", "seed=0", f"env.data_dir={data_dir}",
            f"out={out}", "record=true", *TINY]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "A* on social-proc-home/test (seed 0, 3 episodes)" in printed and "| Suc | SPL |" in printed
    lines = (out / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 3
    rec = json.loads(lines[0])
    assert {"success", "spl", "stl", "psc", "h_coll", "episode_id", "human_count"} <= set(rec)
    terms = {"reward_pointnav", "reward_collision", "reward_proximity", "reward_trajectory"}
    assert terms <= set(rec)  # each reward term's episode sum, for the SCP-term sizes of RESULTS.md
    assert rec["reward_pointnav"] != 0.0 and all(rec[t] >= 0.0 for t in terms - {"reward_pointnav"})  # penalties, logged positive
    summary = json.loads((out / "summary.json").read_text())
    assert summary["meta"]["method"] == "A*" and summary["meta"]["seed"] == 0
    assert summary["metrics"]["success"]["n"] == 3
    assert (out / "trajectories.npz").is_file()
    # Same seed, same numbers.
    again = tmp_path / "again"
    assert main([a if not a.startswith("out=") else f"out={again}" for a in argv if a != "record=true"]) == 0
    assert (again / "episodes.jsonl").read_text() == (out / "episodes.jsonl").read_text()


def test_unknown_dataset_empty_split_and_missing_split_exit_2(data_dir, capsys):
    assert main(["policy=astar", "dataset=social-proc-nowhere", f"env.data_dir={data_dir}", *TINY]) == 2
    assert "social-proc-nowhere" in one_line_error(capsys)
    empty = [a for a in TINY if "episodes_per_scene" not in a] + ["env.extra.episodes_per_scene=0"]
    assert main(["policy=astar", f"env.data_dir={data_dir}", *empty]) == 2
    assert "empty" in one_line_error(capsys)
    assert main(["policy=orca", "dataset=social-proc-hall", "split=train", f"env.data_dir={data_dir}", *TINY]) == 2
    assert "split" in one_line_error(capsys)


def test_bad_policy_keys_and_checkpoints_exit_2(data_dir, tmp_path, capsys):
    assert main(["policy=rrt", *TINY]) == 2
    assert "astar | orca" in one_line_error(capsys)
    assert main(["policy=astar", "bogus=1"]) == 2
    assert "bogus" in one_line_error(capsys)
    assert main(["policy=astar", "env.colour=red"]) == 2
    assert "env.colour" in one_line_error(capsys)
    assert main(["dataset=social-proc-home"]) == 2
    assert "policy" in one_line_error(capsys)
    # A checkpoint of another model shape: trained at 24 px, evaluated at 16 px.
    cfg = env_config(EvalCliConfig(policy="astar", num_envs=1, env={"resolution": 24, "data_dir": str(data_dir),
                                                                  "extra": {"num_scenes": 1, "episodes_per_scene": 3}}))
    env = make_env(cfg)
    torch.manual_seed(0)
    path = save_policy_checkpoint(tmp_path / "policy_final.pt", build_policy(env.observation_spec, env.action_spec,
                                                                            "tiny", hidden_size=16))
    assert main([f"policy={path}", f"env.data_dir={data_dir}", *TINY]) == 2
    assert "another model shape" in one_line_error(capsys)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    assert main([f"policy={tmp_path / 'junk.pt'}", f"env.data_dir={data_dir}", *TINY]) == 2
    assert "junk.pt" in one_line_error(capsys)

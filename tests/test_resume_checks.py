"""resume=true checks the saved run: the config must match (or the change be allowed), a corrupt newest checkpoint falls back."""

from __future__ import annotations

import logging

import pytest
import torch

from falcon.errors import FalconInputError
from falcon.runfiles import read_metrics
from falcon.trainer.ppo_loop import PPOTrainer
from falcon.trainer.resume import config_differences
from fake_socialnav_env import make_fake_env
from trainer_helpers import tiny_config

UPDATES, EVERY = 4, 2


def _config(**changes):
    cfg = tiny_config("resume-check", heads=("count",), updates=UPDATES, checkpoint_every=EVERY)
    for dotted, value in changes.items():
        *parents, leaf = dotted.split("__")
        node = cfg
        for part in parents:
            node = getattr(node, part)
        setattr(node, leaf, value)
    return cfg


@pytest.fixture
def run_dir(tmp_path):
    """A finished 4-update run with full checkpoints at updates 2 and 4."""
    PPOTrainer(_config(), tmp_path, env_factory=make_fake_env).train()
    return tmp_path


def _resume(run_dir, **changes):
    cfg = _config(resume=True, **changes)
    cfg.trainer.total_frames *= 2  # (the frame budget may change)
    return PPOTrainer(cfg, run_dir, env_factory=make_fake_env)


def test_a_changed_key_stops_the_resume_with_one_line_naming_saved_and_given(run_dir):
    with pytest.raises(FalconInputError) as err:
        _resume(run_dir, trainer__lr=1e-3, env__num_envs=8)
    message = str(err.value)
    assert "\n" not in message and "full_000004.pt" in message
    assert "env.num_envs 4 → 8" in message and "trainer.lr 0.00025 → 0.001" in message
    assert "resume_allow_changes=[env.num_envs,trainer.lr]" in message


def test_another_model_is_named_by_its_keys_and_when_allowed_by_the_tensor_that_does_not_fit(run_dir):
    with pytest.raises(FalconInputError, match=r"model.overrides.hidden_size 16 → 32"):
        _resume(run_dir, model__overrides={"hidden_size": 32})
    with pytest.raises(FalconInputError) as err:
        _resume(run_dir, model__overrides={"hidden_size": 32}, resume_allow_changes=["model"])
    assert "is (16, 512) in the checkpoint but (32, 512) in this network" in str(err.value)
    assert "Error(s) in loading" not in str(err.value)


def test_an_allowed_change_resumes_and_free_keys_need_no_allowance(run_dir):
    trainer = _resume(run_dir, trainer__lr=1e-3, trainer__checkpoint_every=1, logger__log_every=1,
                      resume_allow_changes=["trainer.lr"])
    assert trainer.update == UPDATES and trainer.started_from.endswith("full_000004.pt")
    assert trainer.optimizer.param_groups[0]["lr"] == pytest.approx(1e-3)  # the given lr, not the saved one
    summary = trainer.train()
    assert summary["updates"] == 2 * UPDATES


def test_resume_allow_changes_must_name_config_keys(run_dir):
    with pytest.raises(FalconInputError, match="resume_allow_changes"):
        _resume(run_dir, resume_allow_changes=["trainer.learning_rate"])
    assert config_differences({"model": {"overrides": {}}}, {"model": {"overrides": {"hidden_size": 8}}},
                              ["model.overrides"]) == {}


def test_a_corrupt_newest_checkpoint_falls_back_to_the_previous_one_with_a_warning(run_dir, caplog):
    newest = run_dir / "checkpoints" / "full_000004.pt"
    newest.write_bytes(newest.read_bytes()[: newest.stat().st_size // 2])  # truncated
    with caplog.at_level(logging.WARNING, logger="falcon.trainer.resume"):
        trainer = _resume(run_dir)
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "full_000004.pt" in warnings[0] and "resuming from full_000002.pt" in warnings[0]
    assert trainer.update == EVERY
    assert [r["update"] for r in read_metrics(run_dir / "metrics.jsonl")] == [1, 2]  # the rows after it are dropped
    assert trainer.train()["updates"] == 2 * UPDATES
    kept = trainer.checkpoints.full_checkpoints()  # the corrupt file was rewritten at update 4, then pruned
    assert [u for u, _ in kept] == [2 * UPDATES - EVERY, 2 * UPDATES]
    assert all(torch.load(path, weights_only=True)["counters"]["update"] == u for u, path in kept)


def test_no_readable_full_checkpoint_is_one_clear_error(run_dir):
    for path in (run_dir / "checkpoints").glob("full_*.pt"):
        path.write_bytes(b"garbage")
    with pytest.raises(FalconInputError) as err:
        _resume(run_dir)
    message = str(err.value)
    assert "\n" not in message and "no full checkpoint here can be read" in message
    assert "full_000002.pt" in message and "full_000004.pt" in message


def test_at_least_two_full_checkpoints_are_kept():
    cfg = _config()
    cfg.trainer.keep_full_checkpoints = 1
    with pytest.raises(FalconInputError, match="trainer.keep_full_checkpoints"):
        PPOTrainer(cfg, "unused", env_factory=make_fake_env)


def test_a_run_saved_with_the_embree_default_resumes_under_auto():
    # the default moved from embree to auto; the images agree, so an older run continues without resume_allow_changes
    saved = {"env": {"renderer_backend": "embree", "episode_cache_mib": 1024.0}, "trainer": {"lr": 1e-3}}
    given = {"env": {"renderer_backend": "auto", "episode_cache_mib": 0.0}, "trainer": {"lr": 1e-3}}
    assert config_differences(saved, given) == {}
    assert set(config_differences(saved, {**given, "trainer": {"lr": 2e-3}})) == {"trainer.lr"}

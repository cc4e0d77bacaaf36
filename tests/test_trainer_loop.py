"""The PPO loop on the fake env: what it logs, that updates reach the collection policy, guards."""

from __future__ import annotations

import json
import logging

import pytest
import torch
from tensordict import TensorDict

from falcon.errors import FalconInputError
from falcon.runfiles import read_metrics
from falcon.trainer.memory_cap import rss_mib
from falcon.trainer.ppo_loop import PPOTrainer, sequence_minibatches
from fake_socialnav_env import make_fake_env
from trainer_helpers import tiny_config

ALL_HEADS = ("count", "position", "trajectory", "risk", "compass")


def test_sequence_minibatches_split_whole_sequences():
    batch = TensorDict({"x": torch.arange(5 * 4).reshape(5, 4)}, batch_size=[5, 4])
    torch.manual_seed(0)
    parts = sequence_minibatches(batch, 2)
    assert [p.shape for p in parts] == [torch.Size([3, 4]), torch.Size([2, 4])]
    rows = torch.cat([p["x"] for p in parts])
    assert sorted(rows[:, 0].tolist()) == [0, 4, 8, 12, 16]  # every sequence once
    assert all(torch.equal(r, torch.arange(r[0], r[0] + 4)) for r in rows)  # whole, in time order
    torch.manual_seed(1)
    assert [p["x"][:, 0].tolist() for p in sequence_minibatches(batch, 2)] != [p["x"][:, 0].tolist() for p in parts]


def test_short_run_logs_every_term_and_writes_checkpoints(tmp_path, caplog):
    calls = []
    cfg = tiny_config("loop", heads=ALL_HEADS, updates=3, checkpoint_every=2, val_episodes=3)
    with caplog.at_level(logging.INFO):
        summary = PPOTrainer(cfg, tmp_path, env_factory=make_fake_env,
                             callbacks=[lambda batch, info: calls.append((tuple(batch.shape), info["update"]))]).train()
    assert "starts from scratch" in caplog.text
    assert calls == [((4, 8), 0), ((4, 8), 1), ((4, 8), 2)]
    rows = read_metrics(tmp_path / "metrics.jsonl")
    assert [r["update"] for r in rows] == [1, 2, 3] and rows[-1]["frames"] == 96
    names = set().union(*rows)
    expected = {"train/loss_objective", "train/loss_critic", "train/loss_entropy", "train/loss_total", "train/grad_norm",
                "train/entropy", "train/clip_fraction", "train/kl_approx", "value/explained_variance", "advantage/std",
                "reward/step_mean", "fps/total", "fps/collect", "time/env_s", "time/policy_forward_s", "time/update_s",
                "episode/count"}
    if rss_mib() is not None:  # (Linux: /proc)
        expected |= {"memory/rss_mib", "memory/trims", "memory/returned_mib", "memory/footprint_mib"}
    expected |= {f"train/loss_aux_{h}" for h in ALL_HEADS}
    expected |= {"train/aux_count_accuracy", "train/aux_trajectory_ade", "train/aux_position_error"}
    terms = ("pointnav", "collision", "proximity", "trajectory")
    expected |= {f"reward/{t}_step_mean" for t in terms} | {f"episode/{t}_sum" for t in terms}
    expected |= {f"episode/{m}" for m in ("success", "spl", "stl", "psc", "h_coll", "return")}
    assert expected <= names, sorted(expected - names)
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == [
        "full_000002.pt", "full_000003.pt", "policy_000002.pt", "policy_000003.pt", "policy_final.pt"]
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["updates"] == summary["updates"] == 3
    assert summary["validation"]["policy"]["episodes"] == 3 and "random" in summary["validation"]
    assert (tmp_path / "logs" / "loop" / "scalars" / "train" / "loss_objective.csv").is_file()


def test_updates_reach_the_collection_policy(tmp_path):
    trainer = PPOTrainer(tiny_config("shared", heads=("count",), updates=1), tmp_path, env_factory=make_fake_env)
    optimized = {id(p) for group in trainer.optimizer.param_groups for p in group["params"]}
    policy_params = list(trainer.parts.collect_policy.parameters())
    assert {id(p) for p in policy_params} <= optimized
    assert {id(p) for p in trainer.aux_heads.parameters()} <= optimized
    before = [p.detach().clone() for p in policy_params]
    scalars = trainer.train_step()
    assert scalars["train/grad_norm"] > 0
    assert any(not torch.equal(a, b) for a, b in zip(before, policy_params, strict=True))
    trainer._close_collector()


def test_a_used_run_dir_needs_resume(tmp_path):
    PPOTrainer(tiny_config("used", updates=1), tmp_path, env_factory=make_fake_env).train()
    with pytest.raises(FalconInputError, match="resume=true"):
        PPOTrainer(tiny_config("used", updates=1), tmp_path, env_factory=make_fake_env)


def _never(*_):
    raise AssertionError("the env must not be built for a bad config")


@pytest.mark.parametrize(("section", "key", "value", "match"), [
    ("model", "variant", "resnet9000", "model.variant"),
    ("trainer", "num_minibatches", 8, "trainer.num_minibatches"),
    ("trainer", "lr", -1.0, "trainer.lr"),
    ("trainer", "free_memory_slack_mib", 0, "trainer.free_memory_slack_mib"),
    ("aux", "heads", ["count", "gaze"], "aux.heads"),
    ("logger", "backend", "mlflow", "logger.backend"),
    ("viz", "name", "movie", "viz.name"),
    ("env", "split", "dev", "env.split"),
    ("reward", "beta_proximity", -0.1, "beta_proximity"),
])
def test_bad_config_fails_before_any_work(tmp_path, section, key, value, match):
    cfg = tiny_config("bad")
    setattr(getattr(cfg, section), key, value)
    with pytest.raises(FalconInputError, match=match):
        PPOTrainer(cfg, tmp_path, env_factory=_never)


def test_request_stop_ends_after_the_current_update(tmp_path):
    def stop_at_second(batch, info):
        if info["update"] == 1:
            info["trainer"].request_stop()

    summary = PPOTrainer(tiny_config("stop", updates=5), tmp_path, env_factory=make_fake_env,
                         callbacks=[stop_at_second]).train()
    assert summary["updates"] == 2 and (tmp_path / "checkpoints" / "policy_final.pt").is_file()


def test_the_optimizer_is_fused_adam_with_the_configured_settings_and_steps_like_torchs_loop():
    from falcon.trainer.build import build_training

    cfg = tiny_config("fused", heads=("count",))
    parts = build_training(cfg, make_fake_env)
    opt = parts.optimizer
    assert isinstance(opt, torch.optim.Adam) and opt.defaults["fused"] is True
    assert opt.defaults["lr"] == cfg.trainer.lr and opt.defaults["eps"] == cfg.trainer.adam_eps
    params = parts.parameters()
    assert [p for g in opt.param_groups for p in g["params"]] == params
    # the fused kernel applies the same rule as the per-tensor loop (a few steps, float tolerance)
    torch.manual_seed(0)
    copies = [p.detach().clone().requires_grad_() for p in params]
    loop = torch.optim.Adam(copies, lr=cfg.trainer.lr, eps=cfg.trainer.adam_eps, fused=False)
    for _ in range(3):
        grads = [torch.randn_like(p) for p in params]
        for p, q, g in zip(params, copies, grads):
            p.grad, q.grad = g.clone(), g.clone()
        opt.step()
        loop.step()
    for p, q in zip(params, copies):
        torch.testing.assert_close(p.detach(), q.detach(), atol=1e-6, rtol=1e-5)

"""trainer.critic_warmup_updates: the first updates train only the critic and aux heads; the actor and trunk stay."""

from __future__ import annotations

import pytest
import torch

from fake_socialnav_env import make_fake_env
from falcon.errors import FalconInputError
from falcon.runfiles import read_metrics
from falcon.trainer.config import validate_config
from falcon.trainer.ppo_loop import PPOTrainer
from trainer_helpers import tiny_config


def _snapshot(module):
    return [p.detach().clone() for p in module.parameters()]


def _changed(before, module):
    return any(not torch.equal(a, b) for a, b in zip(before, module.parameters(), strict=True))


def test_warmup_freezes_actor_and_trunk_then_releases_them(tmp_path):
    cfg = tiny_config("warmup", heads=("count",), updates=3)
    cfg.trainer.critic_warmup_updates = 2
    trainer = PPOTrainer(cfg, tmp_path, env_factory=make_fake_env)
    net = trainer.net
    actor, trunk, critic = _snapshot(net.actor_head), _snapshot(net.trunk), _snapshot(net.critic_head)
    aux = _snapshot(trainer.aux_heads)
    trainer.train_step()
    trainer.train_step()
    assert not _changed(actor, net.actor_head) and not _changed(trunk, net.trunk)  # frozen during the warm-up
    assert _changed(critic, net.critic_head) and _changed(aux, trainer.aux_heads)  # the critic and the heads learn
    trainer.train_step()
    assert _changed(actor, net.actor_head) and _changed(trunk, net.trunk)  # released after 2 updates
    trainer._close_collector()


def test_warmup_is_logged_and_validated(tmp_path):
    cfg = tiny_config("warmup_log", updates=3)
    cfg.trainer.critic_warmup_updates = 1
    PPOTrainer(cfg, tmp_path, env_factory=make_fake_env).train()
    assert [r["train/critic_warmup"] for r in read_metrics(tmp_path / "metrics.jsonl")] == [1.0, 0.0, 0.0]
    cfg.trainer.critic_warmup_updates = -1
    with pytest.raises(FalconInputError, match=r"trainer\.critic_warmup_updates"):
        validate_config(cfg)

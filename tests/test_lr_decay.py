"""trainer.lr_decay: the learning rate of each update as a function of the frames done (none | linear)."""

from __future__ import annotations

import pytest

from fake_socialnav_env import make_fake_env
from falcon.errors import FalconInputError
from falcon.runfiles import read_metrics
from falcon.trainer.config import TrainerConfig, validate_config
from falcon.trainer.ppo_loop import PPOTrainer, learning_rate
from trainer_helpers import tiny_config


def test_linear_decay_reaches_zero_at_total_frames():
    t = TrainerConfig(lr=1e-3, total_frames=1000, lr_decay="linear")
    assert [learning_rate(t, f) for f in (0, 250, 1000, 2000)] == pytest.approx([1e-3, 7.5e-4, 0.0, 0.0])
    t.lr_decay = "none"
    assert learning_rate(t, 999) == 1e-3


def test_the_optimizer_steps_with_the_scheduled_rate(tmp_path):
    cfg = tiny_config("lr", updates=4)
    cfg.trainer.lr, cfg.trainer.lr_decay = 1e-3, "linear"
    trainer = PPOTrainer(cfg, tmp_path, env_factory=make_fake_env)
    trainer.train()
    per_batch = cfg.env.num_envs * cfg.trainer.rollout_length
    logged = [r["train/lr"] for r in read_metrics(tmp_path / "metrics.jsonl")]
    assert logged == pytest.approx([1e-3 * (1 - k * per_batch / cfg.trainer.total_frames) for k in range(4)])
    assert trainer.optimizer.param_groups[0]["lr"] == pytest.approx(logged[-1])


def test_an_unknown_decay_is_one_clear_error():
    cfg = tiny_config()
    cfg.trainer.lr_decay = "cosine"
    with pytest.raises(FalconInputError, match=r"trainer\.lr_decay.*none.*linear"):
        validate_config(cfg)

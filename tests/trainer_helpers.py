"""TEST HELPER: tiny training configs on the fake SocialNav env (tests/fake_socialnav_env.py)."""

from __future__ import annotations

from falcon.trainer.config import TrainConfig


def tiny_config(name: str = "test", *, heads: tuple[str, ...] = (), num_envs: int = 4, rollout: int = 8,
                updates: int = 3, checkpoint_every: int = 2, seed: int = 0, val_episodes: int = 0) -> TrainConfig:
    """A config that trains in seconds: tiny CNN (hidden 16), 16² depth, small aux heads, one thread."""
    cfg = TrainConfig(name=name, seed=seed)
    cfg.env.num_envs, cfg.env.resolution, cfg.env.max_steps = num_envs, 16, 12
    cfg.model.variant = "tiny"
    cfg.model.overrides = {"hidden_size": 16}
    cfg.aux.heads = list(heads)
    cfg.aux.hidden_size, cfg.aux.num_heads = 8, 2
    t = cfg.trainer
    t.rollout_length, t.total_frames, t.checkpoint_every = rollout, num_envs * rollout * updates, checkpoint_every
    t.num_threads = 1
    t.validation.episodes, t.validation.num_envs = val_episodes, 2
    cfg.logger.progress_bar = False
    return cfg

"""Orchestration of training: config schema, construction, the PPO loop, checkpoints, logging."""

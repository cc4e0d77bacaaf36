"""End-of-training scoring on held-out episodes, and the run summary.

:func:`score_policy` runs a policy over the first episodes of a split, each
once (:func:`falcon.evaluation.runner.evaluate`), and averages their SPEC §8
metrics. The trainer scores its policy and, for
comparison, a uniformly random policy and ``trainer.validation.baselines``
(the policy it started from, A*, ORCA) on the same validation episodes (the
quickstart's table), then writes ``summary.json``.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase

from falcon import keys
from falcon.runfiles import TABLE_METRICS, read_metrics, training_seconds
from falcon.trainer.checkpoint import start_checkpoint

log = logging.getLogger(__name__)


class RandomPolicy:
    """Uniformly random actions from the env's action spec (torch's global RNG)."""

    def __init__(self, action_spec):
        self.action_spec = action_spec

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        return td.set(keys.ACTION, self.action_spec.rand())


def _on_device(policy, device: torch.device):
    def run(td: TensorDictBase) -> TensorDictBase:
        return policy(td.to(device)).to("cpu")

    return run


def score_policy(env: EnvBase, policy, episodes: int, *, deterministic: bool = False, progress: bool = False,
                 desc: str = "validation") -> dict[str, float]:
    """Means of the SPEC §8 metrics over the first ``episodes`` episodes of ``env``, each run once.

    ``env`` must hand out its episodes in order (``episode_order=sequential``);
    the run is :func:`falcon.evaluation.runner.evaluate`. Asking for more
    episodes than the split holds scores them all. Returns each metric's mean
    plus ``episodes`` (how many were scored).
    """
    from falcon.evaluation.runner import base_env_of, evaluate

    listed = getattr(base_env_of(env), "episodes", None)
    if listed is not None and episodes > len(listed):
        log.warning("%s: the split holds %d episodes (< %d asked): scoring them all", desc, len(listed), episodes)
        episodes = len(listed)
    records = evaluate(env, policy, episodes, record=False, progress=progress,
                       actions="argmax" if deterministic else "sampled").records
    names = [n for n in keys.METRIC_NAMES if n != "episode_index" and records and n in records[0]]
    out = {name: float(np.mean([r[name] for r in records])) for name in names}
    out["episodes"] = float(len(records))
    return out


def _comparison_policy(name: str, env, trainer):
    """The policy a validation row ``name`` scores beside the trained one (``random`` or a ``validation.baselines`` entry).

    ``start`` is the policy ``init_from`` loaded, rebuilt from its file (the
    trained network shares its architecture, so the env's primer serves both).
    """
    from falcon.evaluation.policies import load_policy

    if name == "random":
        return RandomPolicy(env.action_spec)
    return load_policy(str(start_checkpoint(trainer.cfg)) if name == "start" else name, env).module


def validate(trainer) -> dict[str, dict[str, float]]:
    """Scores the trained policy (and a random one, and ``validation.baselines``) on the same episodes; {} when disabled.

    Every row draws its sampled actions from torch's RNG seeded with ``cfg.seed`` (the training RNG's
    state is restored after), so each row is the same whichever rows ran before it.
    """
    from falcon.trainer.build import build_env, with_policy_transforms

    cfg = trainer.cfg
    v = cfg.trainer.validation
    if v.episodes == 0:
        return {}
    env_cfg = dataclasses.replace(cfg.env, split=v.split, num_envs=v.num_envs, episode_order="sequential",
                                  humans=cfg.env.humans if v.humans is None else v.humans, max_episodes=v.episodes)
    results = {}
    policies = {"policy": trainer.net.policy}
    if v.random_baseline:
        policies["random"] = None
    no_start = "start" in v.baselines and start_checkpoint(cfg) is None  # pretrained:auto found none of this shape
    if no_start:
        log.info("validation: no start row, the run began from scratch")
    policies.update({name: None for name in v.baselines if not (name == "start" and no_start)})
    device = torch.device(cfg.trainer.device)
    for name, policy in policies.items():
        env = with_policy_transforms(build_env(env_cfg, cfg.reward, cfg.seed, trainer.env_factory), trainer.net)
        if policy is None:
            policy = _comparison_policy(name, env, trainer)
        elif device.type != "cpu":  # the env steps on the CPU, the network lives on the GPU
            policy = _on_device(policy, device)
        was_training = trainer.net.network.training
        trainer.net.network.eval()
        try:
            with torch.random.fork_rng(devices=[torch.cuda.current_device()] if device.type == "cuda" else []):
                torch.manual_seed(cfg.seed)
                results[name] = score_policy(env, policy, v.episodes, deterministic=v.deterministic,
                                             progress=cfg.logger.progress_bar, desc=f"val {name}")
        finally:
            trainer.net.network.train(was_training)
            env.close()
        log.info("validation (%s, %s split, humans=%s): %s", name, v.split, env_cfg.humans,
                 ", ".join(f"{k}={results[name].get(k, float('nan')):.3f}" for k in TABLE_METRICS))
    return results


def final_summary(trainer, *, wall_seconds: float, frames_this_run: int) -> dict:
    """The run's summary: counters, throughput, last training episodes' metrics, validation."""
    cfg = trainer.cfg
    history = read_metrics(trainer.logger.metrics_path) if trainer.logger.metrics_path.exists() else []
    tail = history[-max(1, len(history) // 10):] if history else []
    train_metrics = {}
    for name in TABLE_METRICS + ("return",):
        values = [row[f"episode/{name}"] for row in tail if row.get(f"episode/{name}") is not None]
        if values:
            train_metrics[name] = float(np.mean(values))
    summary = {
        "name": cfg.name,
        "seed": cfg.seed,
        "updates": trainer.update,
        "frames": trainer.frames,
        "episodes": trainer.episodes,
        "started_from": trainer.started_from,
        "wall_seconds": wall_seconds,  # this process's training, from its start or resume to its end
        "training_seconds": training_seconds(history)[-1] if history else 0.0,  # all segments' updates
        "fps": frames_this_run / wall_seconds if wall_seconds > 0 else 0.0,
        "train_last10pct": train_metrics,
        "validation": validate(trainer),
        "validation_split": cfg.trainer.validation.split,
        "policy_checkpoint": str(trainer.checkpoints.policy_path("final")),
    }
    return summary

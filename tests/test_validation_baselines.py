"""``trainer.validation.baselines``: the start the run loaded and A* scored on the trained policy's episodes."""

from __future__ import annotations

import pytest
import torch
from env_fixtures import episode, room_config, room_world
from policy_specs import single_thread  # noqa: F401 (autouse fixture)

from falcon.checkpoints import build_policy_from_checkpoint, save_policy_checkpoint
from falcon.cli.train import format_summary
from falcon.envs.make_env import make_env
from falcon.errors import FalconInputError
from falcon.evaluation.runner import evaluate
from falcon.modules.actor_critic import build_policy
from falcon.trainer.build import with_policy_transforms
from falcon.trainer.config import TrainConfig, validate_config
from falcon.trainer.ppo_loop import PPOTrainer

ROOM = room_world([episode((1.0, 1.0), (1.0 + 0.5 * (k % 3 + 2), 2.0), episode_id=str(k)) for k in range(6)])


def room_factory(env_cfg, reward_cfg, seed):
    return make_env(env_cfg, reward_cfg, seed, world=ROOM)


def _cfg(init_from, baselines) -> TrainConfig:
    cfg = TrainConfig(name="compare", init_from=init_from)
    e = cfg.env
    e.num_envs, e.resolution, e.max_steps, e.humans, e.renderer_threads = 2, 16, 30, False, 1
    cfg.model.variant, cfg.model.overrides = "tiny", {"hidden_size": 16}
    t = cfg.trainer
    t.rollout_length, t.total_frames, t.num_threads, t.num_minibatches, t.lr = 8, 32, 1, 1, 1e-2
    t.validation.episodes, t.validation.num_envs, t.validation.deterministic = 4, 2, True
    t.validation.baselines = baselines
    cfg.logger.progress_bar = False
    return cfg


def test_the_start_and_astar_are_scored_on_the_same_episodes_as_the_trained_policy(tmp_path):
    env = room_factory(room_config(num_envs=1), None, 0)
    start = tmp_path / "start.pt"
    save_policy_checkpoint(start, build_policy(env.observation_spec, env.action_spec, "tiny", hidden_size=16))
    summary = PPOTrainer(_cfg(str(start), ["start", "astar"]), tmp_path / "run", env_factory=room_factory).train()
    rows = summary["validation"]
    assert list(rows) == ["policy", "random", "start", "astar"] and all(r["episodes"] == 4 for r in rows.values())
    assert rows["astar"]["success"] == 1.0  # the oracle in an empty room

    # the start row is the start file itself, scored alone on the same episodes (argmax actions: no draws)
    val = room_factory(room_config(num_envs=2, max_steps=30, humans=False), None, 0)
    net = build_policy_from_checkpoint(start, val.observation_spec, val.action_spec)
    alone = evaluate(with_policy_transforms(val, net), net.policy, 4, progress=False, actions="argmax").records
    assert rows["start"]["num_steps"] == pytest.approx(sum(r["num_steps"] for r in alone) / 4)
    table = format_summary(summary)
    assert "| start (init_from) | 4 |" in table and "| A* | 4 | 100.0 |" in table


def test_each_row_draws_its_sampled_actions_from_the_seed_not_from_the_rows_before_it(tmp_path):
    env = room_factory(room_config(num_envs=1), None, 0)
    start = tmp_path / "start.pt"
    save_policy_checkpoint(start, build_policy(env.observation_spec, env.action_spec, "tiny", hidden_size=16))
    cfg = _cfg(str(start), ["start"])
    cfg.trainer.validation.deterministic = False  # sampled actions: each draw comes from torch's global RNG
    rows = PPOTrainer(cfg, tmp_path / "run", env_factory=room_factory).train()["validation"]

    val = room_factory(room_config(num_envs=2, max_steps=30, humans=False), None, 0)
    net = build_policy_from_checkpoint(start, val.observation_spec, val.action_spec)
    torch.manual_seed(cfg.seed)
    alone = evaluate(with_policy_transforms(val, net), net.policy, 4, progress=False, actions="sampled").records
    assert rows["start"]["num_steps"] == pytest.approx(sum(r["num_steps"] for r in alone) / 4)
    assert rows["start"]["success"] == pytest.approx(sum(r["success"] for r in alone) / 4)


@pytest.mark.parametrize(("init_from", "baselines", "message"), [
    (None, ["start"], "start only with init_from set"),
    (None, ["dijkstra"], "'dijkstra'; accepted: a list of start | astar | orca"),
])
def test_bad_baselines_name_the_field(init_from, baselines, message):
    with pytest.raises(FalconInputError, match="trainer.validation.baselines") as err:
        validate_config(_cfg(init_from, baselines))
    assert message in str(err.value)

"""DAgger from the A* oracle (algorithm=dagger): the loss, the mixing, checkpoints, learning, bad configs."""

from __future__ import annotations

import doctest
import subprocess
import sys

import numpy as np
import pytest
import torch
from dagger_room import room_factory
from env_fixtures import TINY_EXTRA, room_config
from hydra import compose, initialize_config_dir
from policy_specs import action_spec, observation_spec, observations, single_thread  # noqa: F401 (autouse fixture)

from falcon import keys
from falcon.baselines.astar import AStarPolicy
from falcon.checkpoints import build_policy_from_checkpoint
from falcon.envs.make_env import make_env
from falcon.errors import FalconInputError
from falcon.evaluation.runner import evaluate
from falcon.losses import imitation as imitation_loss
from falcon.losses.imitation import EXPERT_ACTION, ImitationLoss
from falcon.modules.actor_critic import build_policy
from falcon.modules.recurrent_core import RECURRENT_STATE_C, RECURRENT_STATE_H
from falcon.runfiles import read_metrics
from falcon.trainer import imitation_config
from falcon.trainer.build import with_policy_transforms
from falcon.trainer.checkpoint import init_policy_from
from falcon.trainer.config import TrainConfig, validate_config
from falcon.trainer.imitation import DAggerTrainer
from falcon.trainer.imitation_policy import EXPERT_ACTED, DAggerPolicy


def test_docstring_examples_run():
    for module in (imitation_loss, imitation_config):
        assert doctest.testmod(module, raise_on_error=False).failed == 0


def test_loss_is_the_cross_entropy_on_the_expert_action_over_replayed_sequences():
    torch.manual_seed(0)
    net = build_policy(observation_spec(16), action_spec(), "tiny", hidden_size=16)
    b, t, layers, hidden = 2, 5, net.variant.lstm_layers, 16
    g = torch.Generator().manual_seed(1)
    data = observations((b, t), 16, g)
    is_init = torch.zeros(b, t, 1, dtype=torch.bool)
    is_init[:, 0] = is_init[1, 3] = True  # an episode start inside row 1
    labels = torch.randint(0, 4, (b, t), generator=g)
    # the hidden states a collector stores: each step's input state, zero at an episode start
    h, c, logits, stored_h, stored_c = torch.zeros(b, layers, hidden), torch.zeros(b, layers, hidden), [], [], []
    with torch.no_grad():
        for step in range(t):
            start = is_init[:, step, :, None]
            h, c = torch.where(start, 0.0, h), torch.where(start, 0.0, c)
            stored_h.append(h)
            stored_c.append(c)
            td = data[:, step].clone().update({keys.IS_INIT: is_init[:, step], RECURRENT_STATE_H: h, RECURRENT_STATE_C: c})
            net.actor_head(net.trunk(td))
            logits.append(td[keys.LOGITS])
            h, c = td["next", RECURRENT_STATE_H], td["next", RECURRENT_STATE_C]
    logits = torch.stack(logits, 1).double().numpy()
    data.update({keys.IS_INIT: is_init, RECURRENT_STATE_H: torch.stack(stored_h, 1),
                 RECURRENT_STATE_C: torch.stack(stored_c, 1), EXPERT_ACTION: labels})
    # by hand: -log(exp(l_label) / sum exp(l)), averaged over the 10 visited states
    picked = np.take_along_axis(logits, labels.numpy()[..., None], -1)[..., 0]
    expected = float(np.mean(np.log(np.exp(logits).sum(-1)) - picked))
    out = ImitationLoss(net.trunk, net.actor_head)(data)
    assert out["loss_imitation"].item() == pytest.approx(expected, rel=1e-4)
    assert out["accuracy"].item() == pytest.approx(float(np.mean(logits.argmax(-1) == labels.numpy())))
    out["loss_imitation"].backward()
    depth_weights = next(net.trunk.encoder.depth_encoder.parameters())
    assert depth_weights.grad is not None and depth_weights.grad.abs().sum() > 0  # the trunk learns from the labels
    assert all(p.grad is None for p in net.critic_head.parameters())  # no critic loss


def _room_env_and_net(num_envs: int = 2):
    env = room_factory(room_config(num_envs=num_envs, humans=False, max_steps=40, episode_order="random"), None, 0)
    net = build_policy(env.observation_spec, env.action_spec, "tiny", hidden_size=16)
    return with_policy_transforms(env, net), net


def test_beta_one_acts_as_the_expert_and_the_labels_are_the_actions():
    env, net = _room_env_and_net()
    env.set_seed(5)
    mixed = env.rollout(60, DAggerPolicy(net, AStarPolicy.from_env(env), beta=1.0), break_when_any_done=False)
    assert torch.equal(mixed[keys.ACTION], mixed[EXPERT_ACTION]) and bool(mixed[EXPERT_ACTED].all())
    env.set_seed(5)
    alone = env.rollout(60, AStarPolicy.from_env(env), break_when_any_done=False)
    assert torch.equal(mixed[keys.ACTION], alone[keys.ACTION])  # the very run of the expert alone
    assert bool((mixed[keys.ACTION] == 0).any())  # it reached goals and STOPped


def test_beta_zero_acts_with_the_learners_samples_and_still_labels_every_state():
    env, net = _room_env_and_net()
    policy = DAggerPolicy(net, AStarPolicy.from_env(env), beta=0.0)
    env.set_seed(5)
    torch.manual_seed(7)
    mixed = env.rollout(40, policy, break_when_any_done=False)
    env.set_seed(5)
    torch.manual_seed(7)
    alone = env.rollout(40, net.policy, break_when_any_done=False)
    assert torch.equal(mixed[keys.ACTION], alone[keys.ACTION]) and not bool(mixed[EXPERT_ACTED].any())
    assert not torch.equal(mixed[EXPERT_ACTION], mixed[keys.ACTION])  # the labels are the expert's, not the actions
    # the expert's slide detector saw the executed action, not its own proposal
    assert np.array_equal(policy.expert.last_action, mixed[keys.ACTION][:, -1].numpy())


def _room_config(updates: int, *, num_envs: int = 4, rollout: int = 16, lr: float = 3e-3, val: int = 0) -> TrainConfig:
    cfg = TrainConfig(name="dagger", algorithm="dagger")
    e = cfg.env
    e.num_envs, e.resolution, e.max_steps, e.humans, e.renderer_threads = num_envs, 16, 40, False, 1
    cfg.model.variant, cfg.model.overrides = "tiny", {"hidden_size": 32}
    t = cfg.trainer
    t.rollout_length, t.total_frames, t.lr, t.num_threads = rollout, num_envs * rollout * updates, lr, 1
    t.checkpoint_every = 2
    t.validation.episodes, t.validation.num_envs = val, 4
    cfg.logger.progress_bar = False
    return cfg


def test_resume_continues_the_run_exactly(tmp_path):
    whole = DAggerTrainer(_room_config(4, rollout=8), tmp_path / "whole", env_factory=room_factory)
    whole.train()

    def stop_after_two(batch, info):
        if info["update"] == 1:
            info["trainer"].request_stop()

    DAggerTrainer(_room_config(4, rollout=8), tmp_path / "cut", env_factory=room_factory,
                  callbacks=[stop_after_two]).train()
    cfg = _room_config(4, rollout=8)
    cfg.resume = True
    resumed = DAggerTrainer(cfg, tmp_path / "cut", env_factory=room_factory)
    assert resumed.update == 2 and resumed.started_from.startswith("resume:")
    resumed.train()
    for name, tensor in whole.net.state_dict().items():
        assert torch.equal(tensor, resumed.net.state_dict()[name]), name
    betas = [row["dagger/beta"] for row in read_metrics(tmp_path / "cut" / "metrics.jsonl")]
    assert betas == pytest.approx([1.0, 0.5, 0.0, 0.0])  # β from 1 to 0 over the first half of the frames


def _lag_one(cfg: TrainConfig) -> TrainConfig:
    cfg.trainer.policy_lag = 1
    return cfg


def test_lag_one_steps_the_expert_in_the_collection_process_with_the_beta_of_each_batch(tmp_path):
    seen = []

    def record(batch, info):
        seen.append(batch.clone())

    cfg = _lag_one(_room_config(4, rollout=8))
    cfg.imitation.expert_stop_margin = 0.05
    trainer = DAggerTrainer(cfg, tmp_path, env_factory=room_factory, callbacks=[record])
    assert trainer.behaviour.expert.cfg.stop_margin == 0.05  # (the collection's copy is made from it)
    trainer.train()
    rows = read_metrics(tmp_path / "metrics.jsonl")
    assert [r["train/policy_lag"] for r in rows] == [0, 1, 0, 1]  # segments of 2 updates: prefetched inside each
    assert [r["dagger/beta"] for r in rows] == pytest.approx([1.0, 0.5, 0.0, 0.0])
    # the worker's copy mixed with each batch's β: it reached the copy with the weights (a buffer)
    assert [r["dagger/expert_share"] for r in rows][::2] == [1.0, 0.0]
    assert torch.equal(seen[0][keys.ACTION], seen[0][EXPERT_ACTION])
    assert 0.0 < rows[1]["dagger/expert_share"] < 1.0
    # the expert ran over there, and its seconds came back in the batch
    assert all(r["time/expert_s"] > 0 and r["time/policy_forward_s"] > 0 for r in rows)
    assert trainer.behaviour.expert.planner.num_replans == 0  # (the trainer's own expert never stepped)


def test_a_lag_one_run_interrupted_and_resumed_equals_the_uninterrupted_one(tmp_path):
    whole = DAggerTrainer(_lag_one(_room_config(6, rollout=8)), tmp_path / "whole", env_factory=room_factory)
    whole.train()

    def stop_after_two(batch, info):
        if info["update"] == 1:  # the end of the first segment (updates 0-1; the next ones prefetch within theirs)
            info["trainer"].request_stop()

    DAggerTrainer(_lag_one(_room_config(6, rollout=8)), tmp_path / "cut", env_factory=room_factory,
                  callbacks=[stop_after_two]).train()
    cfg = _lag_one(_room_config(6, rollout=8))
    cfg.resume = True
    resumed = DAggerTrainer(cfg, tmp_path / "cut", env_factory=room_factory)
    assert resumed.update == 2
    resumed.train()
    for name, tensor in whole.net.state_dict().items():
        assert torch.equal(tensor, resumed.net.state_dict()[name]), name
    keep = ("dagger/", "train/loss", "episode/count")
    rows = [{k: v for k, v in r.items() if k.startswith(keep)} for r in read_metrics(tmp_path / "cut" / "metrics.jsonl")]
    assert rows == [{k: v for k, v in r.items() if k.startswith(keep)}
                    for r in read_metrics(tmp_path / "whole" / "metrics.jsonl")]


@pytest.mark.parametrize("lag", [0, 1])
def test_imitation_beats_the_random_policy_in_an_empty_room(tmp_path, lag):
    """150 updates (~30 s): the learner reaches goals 1-2 m away and STOPs there; a random policy never does.

    With ``policy_lag=1`` (each batch collected by the weights one update old) as well.
    """
    cfg = _room_config(150, val=20)
    cfg.trainer.policy_lag = lag
    summary = DAggerTrainer(cfg, tmp_path, env_factory=room_factory).train()
    policy, random = summary["validation"]["policy"], summary["validation"]["random"]
    assert policy["success"] >= 0.4 and policy["success"] > random["success"] + 0.3, summary["validation"]
    assert policy["spl"] > 0.3


@pytest.fixture(scope="module")
def composed(tiny_data_dir):
    """experiment=pointnav_imitation on the tiny world, shrunk to seconds."""
    from falcon.cli.train import CONF_DIR
    from falcon.trainer.config import register_configs

    register_configs()
    tiny = ["env.split=val", f"env.data_dir={tiny_data_dir}", *(f"+env.extra.{k}={v}" for k, v in TINY_EXTRA.items()),
            "env.num_envs=2", "env.resolution=16", "env.max_steps=30", "env.renderer_threads=1",
            "+model.overrides.hidden_size=16", "trainer.rollout_length=8", "trainer.total_frames=48",
            "trainer.checkpoint_every=2", "trainer.validation.episodes=2", "trainer.validation.num_envs=2",
            "logger.progress_bar=false"]
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        return compose("config", overrides=["experiment=pointnav_imitation", *tiny])


def test_the_experiment_trains_by_dagger_and_its_checkpoint_loads_for_init_from_and_evaluation(composed, tmp_path):
    from falcon.cli.train import run

    assert composed.algorithm == "dagger" and composed.model.variant == "tiny" and composed.env.humans is False
    summary = run(composed, tmp_path)
    assert summary["frames"] == 48 and set(summary["validation"]) == {"policy", "random"}
    assert all(row["dagger/beta"] is not None for row in read_metrics(tmp_path / "metrics.jsonl"))
    path = tmp_path / "checkpoints" / "policy_final.pt"
    env, net = _room_env_and_net()
    report = init_policy_from(net, path, reset_critic=True)  # what init_from=... does for an RL fine-tuning
    critic = [name for name in net.state_dict() if name.startswith("critic_head.")]
    assert critic and report["missing"] == critic and sorted(report["skipped"]) == sorted(critic)
    eval_env = room_factory(room_config(num_envs=2, humans=False, max_steps=20), None, 0)
    loaded = build_policy_from_checkpoint(path, eval_env.observation_spec, eval_env.action_spec)  # as falcon-eval does
    for name in report["loaded"]:
        assert torch.equal(net.state_dict()[name], loaded.state_dict()[name]), name
    result = evaluate(with_policy_transforms(eval_env, loaded), loaded.policy, 2, progress=False)
    assert len(result.records) == 2


@pytest.mark.parametrize(("change", "field"), [
    ({"algorithm": "sarsa"}, "algorithm"),
    ({"imitation.beta_start": 1.5}, "imitation.beta_start"),
    ({"imitation.beta_decay_share": -0.1}, "imitation.beta_decay_share"),
    ({"imitation.expert_stop_margin": 0.2}, "imitation.expert_stop_margin"),
    ({"imitation.expert_stop_margin": -0.01}, "imitation.expert_stop_margin"),
    ({"collector.backend": "multiprocess", "collector.num_workers": 2}, "collector.backend"),
    ({"aux.heads": ["count"]}, "aux.heads"),
])
def test_bad_config_values_name_the_field_and_the_accepted_values(change, field):
    cfg = _room_config(1)
    for dotted, value in change.items():
        section, _, name = dotted.rpartition(".")
        setattr(getattr(cfg, section) if section else cfg, name, value)
    with pytest.raises(FalconInputError) as err:
        validate_config(cfg)
    assert err.value.field == field and "accepted" in str(err.value)
    if field == "algorithm":
        assert "ppo | dagger" in str(err.value)


def test_an_env_without_maps_is_refused_in_one_line(tmp_path):
    from fake_socialnav_env import make_fake_env

    with pytest.raises(FalconInputError, match="needs a SocialNavEnv"):
        DAggerTrainer(_room_config(1), tmp_path, env_factory=make_fake_env)


def test_falcon_train_prints_one_line_for_a_bad_beta(tmp_path):
    out = subprocess.run([sys.executable, "-m", "falcon.cli.train", "experiment=pointnav_imitation",
                          "imitation.beta_end=2", f"hydra.run.dir={tmp_path}/bad"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=300)
    lines = [line for line in out.stderr.strip().splitlines() if line.strip()]
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert lines[-1].startswith("falcon-train: error:") and "imitation.beta_end" in lines[-1] and "[0.0, 1.0]" in lines[-1]

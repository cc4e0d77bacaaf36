"""The continuous (velocity) policy: a TanhNormal head on the same trunk, PPO through it, checkpoints that know it."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import set_recurrent_mode

from falcon import keys
from falcon.checkpoints import build_policy_from_checkpoint, save_policy_checkpoint
from falcon.errors import FalconInputError
from falcon.losses.socialnav_ppo import SocialNavLoss
from falcon.modules.actor_critic import build_policy, spec_action
from falcon.modules.recurrent_core import RECURRENT_STATE_C, RECURRENT_STATE_H

LOW, HIGH = torch.tensor([0.0, -0.7]), torch.tensor([1.0, 0.7])
B, T, HID = 4, 6, 16


def _specs(action: str):
    if action == "velocity":
        act = Bounded(LOW, HIGH, shape=(2,))
        prev = Bounded(LOW, HIGH, shape=(2,))
    else:
        act, prev = Categorical(4), Categorical(5)
    obs = Composite(depth=Bounded(0, 1, (1, 16, 16)), pointgoal=Unbounded((3,)), prev_action=prev)
    return obs, act


def _net(action="velocity"):
    torch.manual_seed(0)
    obs, act = _specs(action)
    return build_policy(obs, act, "tiny", hidden_size=HID), obs, act


def _step_td(obs, batch=(B,)):
    td = obs.rand(batch)
    td.set(keys.IS_INIT, torch.ones(*batch, 1, dtype=torch.bool))
    return td


def test_velocity_actions_are_sampled_inside_the_box_with_finite_log_probs():
    net, obs, _ = _net()
    assert net.action == "velocity" and spec_action(Bounded(LOW, HIGH, shape=(2,))) == "velocity"
    with set_exploration_type(ExplorationType.RANDOM):  # (as collectors run it; the module's default is the mode)
        td = net.policy(_step_td(obs, (256,)))
    action = td[keys.ACTION]
    assert action.shape == (256, 2)
    assert (action >= LOW).all() and (action <= HIGH).all()
    assert torch.isfinite(td[keys.ACTION_LOG_PROB]).all() and td[keys.ACTION_LOG_PROB].shape == (256,)
    # the fresh head spreads its commands over the box (loc ~0, scale ~1), as the discrete head starts near-uniform
    assert action[:, 0].std() > 0.2 and action[:, 1].std() > 0.1


def test_the_mode_is_deterministic_and_sampling_is_not():
    net, obs, _ = _net()
    td = _step_td(obs)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        a = net.policy(td.clone())[keys.ACTION]
        b = net.policy(td.clone())[keys.ACTION]
    assert torch.equal(a, b)
    with set_exploration_type(ExplorationType.RANDOM):
        c = net.policy(td.clone())[keys.ACTION]
        d = net.policy(td.clone())[keys.ACTION]
    assert not torch.equal(c, d)


def test_the_previous_velocity_command_reaches_the_latent():
    net, obs, _ = _net()
    td = _step_td(obs)
    other = td.clone()
    other.set(keys.PREV_ACTION, td[keys.PREV_ACTION].flip(0) + 0.3)
    assert not torch.allclose(net.trunk(td)[keys.LATENT], net.trunk(other)[keys.LATENT])
    assert net.trunk.encoder.action_embedding is None and net.trunk.encoder.action_encoder is not None


def _batch(net, obs):
    """A (B, T) rollout-like batch with the behaviour's log-probs and values, and random advantages."""
    td = obs.rand((B, T))
    is_init = torch.zeros(B, T, 1, dtype=torch.bool)
    is_init[:, 0] = True
    td.set(keys.IS_INIT, is_init)
    layers = net.variant.lstm_layers
    td.set(RECURRENT_STATE_H, torch.zeros(B, T, layers, HID))
    td.set(RECURRENT_STATE_C, torch.zeros(B, T, layers, HID))
    with torch.no_grad(), set_recurrent_mode(True):
        net.policy(td)
        net.value(td)
    td.set("advantage", torch.randn(B, T, 1))
    td.set("value_target", torch.randn(B, T, 1))
    return td


def test_ppo_trains_the_velocity_head_and_the_trunk():
    net, obs, _ = _net()
    loss = SocialNavLoss(net.trunk, net.actor_head_probabilistic, net.critic_head)
    out = loss(_batch(net, obs))
    total = sum(v for k, v in out.items() if k.startswith("loss_"))
    assert torch.isfinite(total)
    assert torch.isfinite(out["entropy"])  # TanhNormal has no closed form: torchrl's Monte-Carlo estimate
    total.backward()
    head = net.actor_head.module[0].weight.grad
    assert head is not None and head.abs().sum() > 0
    encoder = net.trunk.encoder.action_encoder.weight.grad
    assert encoder is not None and encoder.abs().sum() > 0


@pytest.mark.parametrize(("saved", "loaded"), [("velocity", "discrete"), ("discrete", "velocity")])
def test_a_checkpoint_loads_only_into_its_own_action_type(tmp_path, saved, loaded):
    net, _, _ = _net(saved)
    path = save_policy_checkpoint(tmp_path / "policy.pt", net)
    obs, act = _specs(saved)
    again = build_policy_from_checkpoint(path, obs, act)
    assert again.action == saved
    obs, act = _specs(loaded)
    with pytest.raises(FalconInputError, match=f"outputs {saved} actions.*env.action={saved}"):
        build_policy_from_checkpoint(path, obs, act)


def test_a_velocity_policy_refuses_a_discrete_previous_action():
    obs, act = _specs("velocity")
    obs[keys.PREV_ACTION] = Categorical(5)
    with pytest.raises(FalconInputError, match="prev_action"):
        build_policy(obs, act, "tiny")
    with pytest.raises(FalconInputError, match="Bounded"):
        build_policy(obs, Unbounded((2,)), "tiny")


def test_the_velocity_sample_is_a_tensordict_the_env_can_take():
    net, obs, act = _net()
    td = net.policy(_step_td(obs))
    assert isinstance(td, TensorDict) and act.is_in(td[keys.ACTION][0])


def test_falcon_eval_takes_the_action_type_and_sensors_from_the_checkpoint(tmp_path):
    from falcon.evaluation.policies import checkpoint_env_hints

    net, _, _ = _net("velocity")
    path = save_policy_checkpoint(tmp_path / "policy.pt", net)
    assert checkpoint_env_hints(path) == {"sensors": ["depth"], "action": "velocity"}


def test_the_oracles_refuse_velocity_control():
    from falcon.baselines.astar import AStarPolicy
    from falcon.baselines.orca_policy import OrcaPolicy

    class VelocityEnv:  # only the spec is read before the refusal
        action_spec = Bounded(LOW, HIGH, shape=(2,))

    for oracle in (AStarPolicy, OrcaPolicy):
        with pytest.raises(FalconInputError, match="discrete actions.*env.action=discrete"):
            oracle.from_env(VelocityEnv())

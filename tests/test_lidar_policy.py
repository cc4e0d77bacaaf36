"""The lidar in the policy (issue 21): a circular 1-D conv encoder beside the depth one, and checkpoints that record the sensors."""

from __future__ import annotations

import pytest
import torch
from env_fixtures import episode, room_config, room_world
from tensordict.nn import InteractionType, set_interaction_type
from torch import nn
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import Compose, InitTracker, TransformedEnv
from torchrl.modules import set_recurrent_mode

from falcon import keys
from falcon.checkpoints import build_policy_from_checkpoint, load_policy_checkpoint, save_policy_checkpoint
from falcon.errors import FalconInputError
from falcon.evaluation.policies import load_policy
from falcon.envs.make_env import make_base_env
from falcon.modules.actor_critic import build_policy
from falcon.modules.lidar_encoder import LIDAR_LAYERS, LidarEncoder
from falcon.trainer.checkpoint import init_policy_from
from policy_specs import privileged, privileged_keys, recurrent_state, single_thread  # noqa: F401 (autouse fixture)

BEAMS = 64
SIZE = 16


def specs(sensors) -> Composite:
    entries = {keys.POINTGOAL: Unbounded((3,)), keys.PREV_ACTION: Categorical(5, shape=(), dtype=torch.int64)}
    if "depth" in sensors:
        entries[keys.DEPTH] = Bounded(0.0, 1.0, (1, SIZE, SIZE))
    if "lidar" in sensors:
        entries[keys.LIDAR] = Bounded(0.0, 1.0, (1, BEAMS))
    return Composite(entries)


def actions() -> Categorical:
    return Categorical(4, shape=(), dtype=torch.int64)


def room_env(sensors):
    world = room_world([episode((1.5, 1.5), (6.5, 4.5), humans=[((4.0, 1.0), (4.0, 5.0), (6.0, 2.0))])])
    return make_base_env(room_config(num_envs=3, sensors=sensors, lidar_beams=BEAMS), world=world)


# --- the encoder -----------------------------------------------------------------------------
def test_the_lidar_convs_wrap_around_the_scan():
    torch.manual_seed(0)
    enc = LidarEncoder(1, BEAMS, hidden_size=16)
    stride = 1
    for _, _, s in LIDAR_LAYERS:
        stride *= s
    scan = torch.rand(2, 1, BEAMS)
    with torch.no_grad():
        rolled = enc.convs(torch.roll(scan, stride, dims=-1))
        # circular padding: turning the scan by the total stride turns the feature map by one, edges included
        torch.testing.assert_close(rolled, torch.roll(enc.convs(scan), 1, dims=-1), rtol=0, atol=1e-6)
        zero_padded = nn.Sequential(*(nn.Conv1d(m.in_channels, m.out_channels, m.kernel_size, m.stride, m.padding)
                                      if isinstance(m, nn.Conv1d) else m for m in enc.convs))
        zero_padded.load_state_dict(enc.convs.state_dict())
        assert not torch.allclose(zero_padded(torch.roll(scan, stride, dims=-1)), torch.roll(zero_padded(scan), 1, -1))
    assert enc(torch.rand(3, 5, 1, BEAMS)).shape == (3, 5, 16)


def test_too_few_beams_for_the_encoder_is_one_clear_error():
    with pytest.raises(FalconInputError, match="observation_spec.lidar"):
        build_policy(Composite({**specs(["lidar"]), keys.LIDAR: Bounded(0.0, 1.0, (1, 2))}), actions(), "tiny")
    with pytest.raises(FalconInputError, match="'depth' or 'lidar'"):
        build_policy(specs([]), actions(), "tiny")


# --- the policy ------------------------------------------------------------------------------
@pytest.mark.parametrize("sensors", [["lidar"], ["depth", "lidar"]], ids="+".join)
def test_the_policy_builds_and_trains_on_the_env_s_lidar(sensors):
    base = room_env(sensors)
    torch.manual_seed(0)
    net = build_policy(base.observation_spec, base.action_spec, "tiny", hidden_size=32)
    assert net.sensors == tuple(sensors)
    encoder = net.trunk.encoder
    assert (encoder.depth_encoder is not None) == ("depth" in sensors) and encoder.lidar_encoder is not None
    assert set(net.trunk.in_keys) & set(keys.POLICY_INPUT_KEYS) == {*sensors, keys.POINTGOAL, keys.PREV_ACTION}
    assert not any(isinstance(k, tuple) and keys.PRIVILEGED in k for k in net.trunk.in_keys)
    env = TransformedEnv(base, Compose(InitTracker(), net.make_primer()))
    rollout = env.rollout(4, net.policy, break_when_any_done=False)  # (B, T) with the collector's keys
    assert rollout[keys.ACTION].shape == (3, 4)
    with set_recurrent_mode(True):
        value = net.value(rollout.clone())[keys.STATE_VALUE]
        logits = net.policy(rollout.clone())[keys.LOGITS]
    assert value.shape == (3, 4, 1) and logits.shape == (3, 4, 4)
    (value.pow(2).mean() + logits.logsumexp(-1).mean()).backward()
    for name in ("lidar_encoder", "depth_encoder") if "depth" in sensors else ("lidar_encoder",):
        grads = [p.grad for p in getattr(encoder, name).parameters()]
        assert all(g is not None for g in grads) and sum(g.abs().sum() for g in grads) > 0, name
    env.close()


def test_the_lidar_features_feed_the_same_trunk_beside_the_depth_ones():
    torch.manual_seed(0)
    both = build_policy(specs(["depth", "lidar"]), actions(), "tiny", hidden_size=32)
    lidar = build_policy(specs(["lidar"]), actions(), "tiny", hidden_size=32)
    depth = build_policy(specs(["depth"]), actions(), "tiny", hidden_size=32)
    width = [net.trunk.lstm.lstm.input_size for net in (both, lidar, depth)]
    assert width[0] == width[1] + 32 == width[2] + 32  # depth and lidar features (32 each) side by side
    names = "".join(both.state_dict())
    assert "depth_encoder" in names and "lidar_encoder" in names
    assert "lidar_encoder" not in "".join(depth.state_dict()) and "depth_encoder" not in "".join(lidar.state_dict())
    # the logits change with the lidar scan: the policy reads it
    g = torch.Generator().manual_seed(1)
    td = specs(["depth", "lidar"]).rand((4,)).set(keys.IS_INIT, torch.ones(4, 1, dtype=torch.bool))
    td.update(recurrent_state((4,), 2, 32, g))
    with torch.no_grad(), set_interaction_type(InteractionType.DETERMINISTIC):
        ref = both.policy(td.clone())[keys.LOGITS]
        other = both.policy(td.clone().set(keys.LIDAR, torch.rand(4, 1, BEAMS, generator=g)))[keys.LOGITS]
    assert not torch.allclose(ref, other)


def test_privileged_keys_do_not_reach_a_lidar_policy():
    torch.manual_seed(0)
    net = build_policy(specs(["lidar"]), actions(), "tiny", hidden_size=32)
    g = torch.Generator().manual_seed(0)
    td = specs(["lidar"]).rand((4,)).set(keys.IS_INIT, torch.ones(4, 1, dtype=torch.bool))
    td.update(recurrent_state((4,), 2, 32, g))
    td.update(privileged((4,), g))
    with torch.no_grad(), set_interaction_type(InteractionType.DETERMINISTIC):
        ref = net.policy(td.clone())[keys.LOGITS]
        changed = td.clone()
        for key in privileged_keys():
            value = changed.get(key)
            changed.set(key, ~value if value.dtype == torch.bool else value + 1)
        assert torch.equal(net.policy(changed)[keys.LOGITS], ref)


# --- checkpoints -----------------------------------------------------------------------------
@pytest.mark.parametrize("trained, env", [(["lidar"], ["depth"]), (["depth", "lidar"], ["lidar"]),
                                          (["depth"], ["depth", "lidar"])])
def test_a_checkpoint_into_an_env_of_other_sensors_is_one_clear_error(tmp_path, trained, env):
    net = build_policy(specs(trained), actions(), "tiny", hidden_size=32)
    path = save_policy_checkpoint(tmp_path / "policy_final.pt", net)
    assert load_policy_checkpoint(path)["sensors"] == trained
    with pytest.raises(FalconInputError) as info:
        build_policy_from_checkpoint(path, specs(env), actions())
    message = str(info.value)
    assert "\n" not in message and "field 'sensors'" in message and str(path) in message
    assert f"reads the sensors {trained}" in message and f"env.sensors=[{', '.join(trained)}]" in message
    # the same through evaluation's loader (falcon-eval), and through init_from (falcon-train)
    with pytest.raises(FalconInputError, match=r"env\.sensors=\[") as info:
        load_policy(str(path), type("Env", (), {"observation_spec": specs(env), "action_spec": actions()})())
    assert "\n" not in str(info.value)
    with pytest.raises(FalconInputError, match="field 'init_from'.*reads the sensors"):
        init_policy_from(build_policy(specs(env), actions(), "tiny", hidden_size=32), path)


def test_a_checkpoint_of_the_same_sensors_loads_in_any_order(tmp_path):
    torch.manual_seed(0)
    net = build_policy(specs(["depth", "lidar"]), actions(), "tiny", hidden_size=32)
    path = save_policy_checkpoint(tmp_path / "p.pt", net)
    reordered = Composite({k: specs(["depth", "lidar"])[k] for k in (keys.LIDAR, keys.PREV_ACTION, keys.DEPTH,
                                                                      keys.POINTGOAL)})
    loaded = build_policy_from_checkpoint(path, reordered, actions())
    assert loaded.sensors == ("depth", "lidar")
    for name, tensor in net.state_dict().items():
        assert torch.equal(loaded.state_dict()[name], tensor), name
    init_policy_from(build_policy(specs(["depth", "lidar"]), actions(), "tiny", hidden_size=32), path)


def test_a_checkpoint_from_before_the_lidar_is_a_depth_policy(tmp_path):
    net = build_policy(specs(["depth"]), actions(), "tiny", hidden_size=32)
    path = tmp_path / "old.pt"
    payload = torch.load(save_policy_checkpoint(path, net), weights_only=True)
    del payload["sensors"]  # what every checkpoint written before the lidar holds
    torch.save(payload, path)
    assert build_policy_from_checkpoint(path, specs(["depth"]), actions()).sensors == ("depth",)
    with pytest.raises(FalconInputError, match=r"reads the sensors \['depth'\] but this env gives \['lidar'\]"):
        build_policy_from_checkpoint(path, specs(["lidar"]), actions())


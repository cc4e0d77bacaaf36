"""Checkpoints: atomic writes, policy-only loading without aux heads, full round trips, init-from, misfit messages."""

from __future__ import annotations

import random

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from falcon import keys
from falcon.errors import FalconInputError
from falcon.evaluation.policies import load_policy
from falcon.modules.actor_critic import build_policy
from falcon.modules.aux_heads import build_aux_heads
from falcon.atomic import torch_save as atomic_torch_save
from falcon.checkpoints import build_policy_from_checkpoint, load_policy_checkpoint, save_policy_checkpoint
from falcon.trainer.checkpoint import (
    CheckpointDir,
    capture_rng_state,
    init_policy_from,
    load_full_checkpoint,
    restore_full_checkpoint,
    restore_rng_state,
    save_full_checkpoint,
)
from fake_socialnav_env import FakeSocialNavEnv


@pytest.fixture(scope="module")
def env():
    return FakeSocialNavEnv(num_envs=2, resolution=16)


def _net(env, **overrides):
    return build_policy(env.observation_spec, env.action_spec, "tiny", hidden_size=16, **overrides)


def _logits(net, env):
    env.set_seed(3)
    td = env.reset().set(keys.IS_INIT, torch.ones(2, 1, dtype=torch.bool))
    td = TensorDict({k: td[k] for k in keys.OBSERVATION_KEYS + (keys.IS_INIT,)}, batch_size=[2])
    with torch.no_grad():
        return net.actor_head(net.trunk(td))[keys.LOGITS]


def test_atomic_save_leaves_no_partial_file(tmp_path):
    path = tmp_path / "x.pt"
    atomic_torch_save({"a": torch.ones(2)}, path)

    class Unpicklable:
        def __reduce__(self):
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        atomic_torch_save({"a": torch.zeros(2), "b": Unpicklable()}, path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.pt"]  # no temp file left behind
    assert torch.equal(torch.load(path, weights_only=True)["a"], torch.ones(2))  # the old file is intact


def test_policy_checkpoint_loads_for_evaluation_without_aux_heads(tmp_path, env):
    torch.manual_seed(0)
    net = _net(env)
    heads = build_aux_heads(["count", "trajectory"], latent_size=16, hidden_size=8, num_heads=2)
    save_full_checkpoint(tmp_path / "full.pt", net=net, aux_heads=heads, optimizer=torch.optim.Adam(net.parameters()),
                         counters={"update": 1})
    path = save_policy_checkpoint(tmp_path / "policy.pt", net, meta={"update": 7})
    payload = torch.load(path, weights_only=True)  # plain tensors and builtins only
    assert not any("aux" in k for k in payload["network"])
    assert payload["meta"]["update"] == 7
    for source in (path, tmp_path / "full.pt"):  # a full checkpoint also serves its policy
        loaded = build_policy_from_checkpoint(source, env.observation_spec, env.action_spec)
        assert loaded.variant == net.variant
        torch.testing.assert_close(_logits(loaded, env), _logits(net, env))


def test_policy_checkpoint_errors_are_one_line(tmp_path, env):
    with pytest.raises(FalconInputError, match="no such policy checkpoint"):
        load_policy_checkpoint(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(FalconInputError, match="cannot read"):
        load_policy_checkpoint(tmp_path / "junk.pt")
    torch.save({"format": "other"}, tmp_path / "other.pt")
    with pytest.raises(FalconInputError, match="format"):
        load_policy_checkpoint(tmp_path / "other.pt")
    save_policy_checkpoint(tmp_path / "p.pt", _net(env))
    big = FakeSocialNavEnv(num_envs=2, resolution=32)
    with pytest.raises(FalconInputError, match="do not fit"):
        build_policy_from_checkpoint(tmp_path / "p.pt", big.observation_spec, big.action_spec)


def test_full_checkpoint_round_trip_restores_weights_optimizer_and_rng(tmp_path, env):
    torch.manual_seed(0)
    net = _net(env)
    heads = build_aux_heads(["count"], latent_size=16, hidden_size=8, num_heads=2)
    params = list(net.parameters()) + list(heads.parameters())
    opt = torch.optim.Adam(params, lr=1e-3)
    sum(p.sum() for p in params).backward()
    opt.step()
    random.seed(5), np.random.seed(5), torch.manual_seed(5)
    save_full_checkpoint(tmp_path / "full.pt", net=net, aux_heads=heads, optimizer=opt, counters={"update": 3, "frames": 96})
    expected = (random.random(), np.random.rand(), torch.rand(1))

    torch.manual_seed(1)
    net2, heads2 = _net(env), build_aux_heads(["count"], latent_size=16, hidden_size=8, num_heads=2)
    opt2 = torch.optim.Adam(list(net2.parameters()) + list(heads2.parameters()), lr=1e-3)
    counters = restore_full_checkpoint(load_full_checkpoint(tmp_path / "full.pt"), net=net2, aux_heads=heads2, optimizer=opt2)
    assert counters == {"update": 3, "frames": 96}
    assert (random.random(), np.random.rand(), torch.rand(1)) == expected
    for a, b in zip(list(net.network.state_dict().values()) + list(heads.state_dict().values()),
                    list(net2.network.state_dict().values()) + list(heads2.state_dict().values()), strict=True):
        assert torch.equal(a, b)
    s1, s2 = opt.state_dict()["state"], opt2.state_dict()["state"]
    assert s1.keys() == s2.keys() and all(torch.equal(s1[k]["exp_avg"], s2[k]["exp_avg"]) for k in s1)


def test_rng_state_round_trip():
    state = capture_rng_state()
    a = (random.random(), np.random.rand(), torch.rand(2))
    restore_rng_state(state)
    b = (random.random(), np.random.rand(), torch.rand(2))
    assert a[0] == b[0] and a[1] == b[1] and torch.equal(a[2], b[2])


def test_init_from_is_non_strict_and_resets_the_critic(tmp_path, env):
    torch.manual_seed(0)
    pretrained = _net(env)
    save_policy_checkpoint(tmp_path / "pre.pt", pretrained)
    torch.manual_seed(1)
    fresh = _net(env)
    critic_before = fresh.critic_head.module.weight.detach().clone()
    report = init_policy_from(fresh, tmp_path / "pre.pt", reset_critic=True)
    assert torch.equal(fresh.critic_head.module.weight, critic_before)
    assert all(name.startswith("critic_head.") for name in report["skipped"])
    torch.testing.assert_close(_logits(fresh, env), _logits(pretrained, env))
    report = init_policy_from(_net(env), tmp_path / "pre.pt", reset_critic=False)
    assert "critic_head.module.weight" in report["loaded"] and not report["skipped"]


def test_weights_of_another_shape_name_the_first_tensor_and_both_shapes(tmp_path, env):
    """init_from, resume and evaluation each say which tensor does not fit, in one line (not torch's list)."""
    save_policy_checkpoint(tmp_path / "small.pt", _net(env))
    wide = build_policy(env.observation_spec, env.action_spec, "tiny", hidden_size=32)
    with pytest.raises(FalconInputError) as init_err:
        init_policy_from(wide, tmp_path / "small.pt")
    with pytest.raises(FalconInputError) as eval_err:  # falcon-eval policy=PATH.pt's loader
        load_policy(str(tmp_path / "small.pt"), FakeSocialNavEnv(num_envs=2, resolution=32))
    net = _net(env)
    save_full_checkpoint(tmp_path / "full.pt", net=net, aux_heads=None, optimizer=torch.optim.Adam(net.parameters()),
                         counters={"update": 2})
    with pytest.raises(FalconInputError) as resume_err:
        restore_full_checkpoint(load_full_checkpoint(tmp_path / "full.pt"), net=wide, aux_heads=None,
                                optimizer=torch.optim.Adam(wide.parameters()), path=tmp_path / "full.pt")
    fc = "'trunk.encoder_module.module.depth_encoder.fc.1.weight'"
    assert f"tensor {fc} is (16, 512) in the checkpoint but (32, 512) in this network" in str(init_err.value)
    assert f"tensor {fc} is (16, 512) in the checkpoint but (16, 2048) in this network" in str(eval_err.value)
    assert f"tensor {fc} is (16, 512) in the checkpoint but (32, 512) in this network" in str(resume_err.value)
    for err in (init_err, eval_err, resume_err):
        assert "\n" not in str(err.value) and "Error(s) in loading" not in str(err.value)


def test_checkpoint_dir_lists_and_prunes(tmp_path, env):
    folder = CheckpointDir(tmp_path / "ck", keep_full=2)
    assert folder.latest_full() is None
    net = _net(env)
    opt = torch.optim.Adam(net.parameters())
    for update in (2, 4, 10):
        save_full_checkpoint(folder.full_path(update), net=net, aux_heads=None, optimizer=opt, counters={"update": update})
        folder.prune()
    assert [u for u, _ in folder.full_checkpoints()] == [4, 10]
    assert folder.latest_full().name == "full_000010.pt"
    with pytest.raises(FalconInputError, match="keep_full"):
        CheckpointDir(tmp_path, keep_full=1)  # (a corrupt newest checkpoint needs one before it to fall back to)

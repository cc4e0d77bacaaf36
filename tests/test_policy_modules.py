"""The actor-critic assembled from env specs: outputs, sampling, checkpoints, collectors, errors."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import InteractionType, set_interaction_type
from torchrl.collectors import Collector
from torchrl.data import Bounded, Categorical, Composite, OneHot, Unbounded
from torchrl.envs import InitTracker, TransformedEnv
from torchrl.envs.utils import check_env_specs
from torchrl.modules import set_recurrent_mode

from falcon import keys
from falcon.errors import FalconInputError
from falcon.modules.actor_critic import build_policy
from falcon.modules.aux_heads import build_aux_heads
from falcon.modules.recurrent_core import RECURRENT_STATE_H
from falcon.modules.variants import VARIANTS, get_variant
from fake_privileged_env import FakePrivilegedEnv
from policy_specs import action_spec, observation_spec, observations, single_thread  # noqa: F401 (autouse fixture)


def _step_td(batch: int, size: int, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    return observations((batch,), size, g).set(keys.IS_INIT, torch.ones(batch, 1, dtype=torch.bool))


@pytest.mark.parametrize("variant", ["tiny", "falcon_mini"])
def test_policy_outputs(variant):
    torch.manual_seed(0)
    net = build_policy(observation_spec(64), action_spec(), variant)
    td = net.policy(_step_td(5, 64))
    hidden = VARIANTS[variant].hidden_size
    assert td[keys.LATENT].shape == (5, hidden)
    assert td[keys.LOGITS].shape == (5, 4)
    assert td[keys.ACTION].dtype == torch.int64 and td[keys.ACTION].shape == (5,)
    assert ((td[keys.ACTION] >= 0) & (td[keys.ACTION] < 4)).all()
    expected_lp = torch.log_softmax(td[keys.LOGITS], -1).gather(-1, td[keys.ACTION][:, None]).squeeze(-1)
    torch.testing.assert_close(td[keys.ACTION_LOG_PROB], expected_lp)
    assert td["next", RECURRENT_STATE_H].shape == (5, 2, hidden)
    net.value(td)
    assert td[keys.STATE_VALUE].shape == (5, 1)
    # the actor head starts near-uniform (orthogonal init, gain 0.01)
    assert td[keys.LOGITS].std(-1).max() < 0.1


def test_deterministic_mode_takes_argmax():
    net = build_policy(observation_spec(64), action_spec(), "tiny")
    net.actor_head.module.bias.data = torch.tensor([0.0, 3.0, 0.0, 0.0])
    with set_interaction_type(InteractionType.DETERMINISTIC):
        td = net.policy(_step_td(6, 64))
    assert (td[keys.ACTION] == td[keys.LOGITS].argmax(-1)).all()


def test_head_only_actor_and_critic_on_a_latent():
    """The composite loss runs the trunk once, then these heads on the latent it wrote."""
    net = build_policy(observation_spec(64), action_spec(), "tiny")
    latent = TensorDict({keys.LATENT: torch.randn(3, 7, 64)}, [3, 7])
    out = net.actor_head_probabilistic(latent.clone())
    assert out[keys.ACTION].shape == (3, 7) and out[keys.ACTION_LOG_PROB].shape == (3, 7)
    dist = net.actor_head_probabilistic.get_dist(latent.clone())
    torch.testing.assert_close(dist.log_prob(out[keys.ACTION]), out[keys.ACTION_LOG_PROB])
    assert net.critic_head(latent.clone())[keys.STATE_VALUE].shape == (3, 7, 1)
    # no parameter duplicated between operators: one set, held by the network dict
    ids = {id(p) for p in net.parameters()}
    assert all(id(p) in ids for p in net.policy.parameters())
    assert all(id(p) in ids for p in net.value.parameters())


def test_recurrent_mode_policy_and_value():
    net = build_policy(observation_spec(48), action_spec(), "tiny")
    g = torch.Generator().manual_seed(1)
    td = observations((2, 6), 48, g)
    is_init = torch.zeros(2, 6, 1, dtype=torch.bool)
    is_init[:, 0] = True
    is_init[1, 3] = True
    td[keys.IS_INIT] = is_init
    with set_recurrent_mode(True):
        net.value(net.policy(td))
    assert td[keys.LOGITS].shape == (2, 6, 4) and td[keys.STATE_VALUE].shape == (2, 6, 1)


def test_one_hot_action_spec():
    net = build_policy(observation_spec(48), OneHot(4), "tiny")
    td = net.policy(_step_td(3, 48))
    assert td[keys.ACTION].shape == (3, 4) and (td[keys.ACTION].sum(-1) == 1).all()


def test_sizes_come_from_the_specs():
    obs = Composite(
        {
            keys.DEPTH: Bounded(0.0, 1.0, (7, 2, 32, 48)),  # batched spec (7 envs), 2 channels, non-square
            keys.POINTGOAL: Unbounded((7, 3)),
            keys.PREV_ACTION: Categorical(7, shape=(7,)),
        },
        shape=(7,),
    )
    net = build_policy(obs, Categorical(6, shape=(7,)), "tiny", hidden_size=16)
    assert net.num_actions == 6
    assert net.trunk.encoder.depth_encoder.in_channels == 2
    assert net.trunk.encoder.action_embedding.num_embeddings == 7
    g = torch.Generator().manual_seed(0)
    td = TensorDict(
        {
            keys.DEPTH: torch.rand(7, 2, 32, 48, generator=g),
            keys.POINTGOAL: torch.randn(7, 3, generator=g),
            keys.PREV_ACTION: torch.randint(0, 7, (7,), generator=g),
            keys.IS_INIT: torch.ones(7, 1, dtype=torch.bool),
        },
        [7],
    )
    assert net.policy(td)[keys.LOGITS].shape == (7, 6)


def test_policy_checkpoint_loads_without_aux_heads():
    torch.manual_seed(0)
    net = build_policy(observation_spec(48), action_spec(), "tiny")
    heads = build_aux_heads(["count", "position", "trajectory"], latent_size=64)
    sd = net.state_dict()
    assert sd and all(k.split(".")[0] in {"trunk", "actor_head", "critic_head"} for k in sd)
    assert len({v.data_ptr() for v in sd.values()}) == len(sd)  # every weight stored once
    assert sum(v.numel() for v in sd.values()) == sum(p.numel() for p in net.parameters())
    head_params = {id(p) for p in heads.parameters()}
    assert not head_params & {id(p) for p in net.parameters()}
    torch.manual_seed(1)
    fresh = build_policy(observation_spec(48), action_spec(), "tiny")
    fresh.load_state_dict(sd, strict=True)
    td = _step_td(4, 48)
    with set_interaction_type(InteractionType.DETERMINISTIC):
        torch.testing.assert_close(net.policy(td.clone())[keys.LOGITS], fresh.policy(td.clone())[keys.LOGITS])


def test_collector_carries_and_resets_recurrent_state():
    """With InitTracker + the primer, the hidden state flows step to step and is zero at episode starts."""
    torch.manual_seed(0)
    env = TransformedEnv(FakePrivilegedEnv(num_envs=3, res=16, max_steps=5, p_done=0.2), InitTracker())
    net = build_policy(env.observation_spec, env.action_spec, "tiny", hidden_size=16)
    env.append_transform(net.make_primer())
    check_env_specs(env)
    collector = Collector(env, net.policy, frames_per_batch=3 * 12, total_frames=3 * 12)
    batch = next(iter(collector))
    collector.shutdown()
    assert batch.batch_size == (3, 12)
    h = batch[RECURRENT_STATE_H]
    starts = batch[keys.IS_INIT].squeeze(-1)
    assert starts[:, 0].all() and starts[:, 1:].any()
    assert (h[starts] == 0).all()  # reset at every episode start
    assert (h[~starts].abs().sum((-1, -2)) > 0).all()  # carried inside episodes
    carried = ~starts[:, 1:]
    torch.testing.assert_close(h[:, 1:][carried], batch["next", RECURRENT_STATE_H][:, :-1][carried])
    # and the same rollout replayed in recurrent mode gives the collected logits
    with set_recurrent_mode(True), torch.no_grad():
        replay = net.policy(batch.exclude(keys.LOGITS, keys.LATENT).clone())
    torch.testing.assert_close(replay[keys.LOGITS], batch[keys.LOGITS], atol=1e-5, rtol=0)


def test_bad_specs_and_variants_raise_one_clear_error():
    obs = observation_spec(48)
    with pytest.raises(FalconInputError, match="depth"):
        build_policy(Composite({k: obs[k] for k in obs.keys() if k != keys.DEPTH}), action_spec(), "tiny")
    bad_prev = obs.clone()
    bad_prev[keys.PREV_ACTION] = Categorical(4)
    with pytest.raises(FalconInputError, match="prev_action"):
        build_policy(bad_prev, action_spec(), "tiny")
    with pytest.raises(FalconInputError, match="accepted"):
        build_policy(obs, action_spec(), "resnet9000")
    with pytest.raises(FalconInputError, match="groups"):
        get_variant("falcon", groups=5)
    with pytest.raises(FalconInputError, match="hidden_sizes"):
        get_variant("tiny", hidden_sizes=3)
    with pytest.raises(FalconInputError, match="action"):
        build_policy(obs, Unbounded((2,)), "tiny")

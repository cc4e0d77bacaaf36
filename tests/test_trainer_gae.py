"""GAE with recurrent bootstrapping against a NumPy recomputation; next values against the trunk."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.collectors import Collector

from falcon import keys
from falcon.envs.config import EnvConfig
from falcon.modules.actor_critic import build_policy
from falcon.trainer.advantage import ADVANTAGE, VALUE_TARGET, compute_gae, next_state_values
from falcon.trainer.build import with_policy_transforms
from fake_socialnav_env import make_fake_env


@pytest.fixture(autouse=True)
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def numpy_gae(reward, value, next_value, done, terminated, gamma, lam):
    """Textbook backward recursion (stable-baselines3 style), one row at a time."""
    b, t = reward.shape
    adv = np.zeros((b, t))
    for row in range(b):
        last = 0.0
        for step in reversed(range(t)):
            delta = reward[row, step] + gamma * next_value[row, step] * (1 - terminated[row, step]) - value[row, step]
            last = delta + gamma * lam * (1 - done[row, step]) * last
            adv[row, step] = last
    return adv, adv + value


def test_gae_matches_numpy_with_truncation_and_termination():
    gen = torch.Generator().manual_seed(0)
    b, t = 3, 7
    value = torch.randn(b, t, 1, generator=gen)
    reward = torch.randn(b, t, 1, generator=gen)
    goal_next = torch.randn(b, t, 3, generator=gen)
    terminated = torch.zeros(b, t, 1, dtype=torch.bool)
    truncated = torch.zeros(b, t, 1, dtype=torch.bool)
    terminated[0, 2] = terminated[2, 6] = True  # ends inside and at the batch's last step
    truncated[1, 3] = truncated[0, 5] = True  # time limits: bootstrap from V(next)
    done = terminated | truncated
    batch = TensorDict({
        keys.STATE_VALUE: value,
        "next": {keys.REWARD: reward, "done": done, "terminated": terminated, keys.POINTGOAL: goal_next},
    }, batch_size=[b, t])
    linear = torch.nn.Linear(3, 1)
    value_module = TensorDictModule(linear, in_keys=[keys.POINTGOAL], out_keys=[keys.STATE_VALUE])
    compute_gae(batch, value_module, gamma=0.9, gae_lambda=0.8)

    v = value.squeeze(-1).numpy().astype(np.float64)
    with torch.no_grad():
        v_next_obs = linear(goal_next).squeeze(-1).numpy().astype(np.float64)
    d, term = done.squeeze(-1).numpy(), terminated.squeeze(-1).numpy()
    nv = np.zeros((b, t))
    for row in range(b):
        for step in range(t):
            if term[row, step]:
                nv[row, step] = 0.0
            elif d[row, step] or step == t - 1:
                nv[row, step] = v_next_obs[row, step]
            else:
                nv[row, step] = v[row, step + 1]
    adv, target = numpy_gae(reward.squeeze(-1).numpy(), v, nv, d, term, 0.9, 0.8)
    np.testing.assert_allclose(batch[ADVANTAGE].squeeze(-1).numpy(), adv, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(batch[VALUE_TARGET].squeeze(-1).numpy(), target, rtol=1e-5, atol=1e-5)


def test_next_values_equal_the_trunk_on_next_observations():
    """Bootstrapped V(next) from the stored recurrent state equals the value the next step computed."""
    torch.manual_seed(0)
    env = make_fake_env(EnvConfig(num_envs=3, resolution=16, max_steps=5), None, seed=1)
    net = build_policy(env.observation_spec, env.action_spec, "tiny", hidden_size=16)
    env = with_policy_transforms(env, net)
    policy = TensorDictSequential(net.trunk, net.critic_head, net.actor_head_probabilistic)
    collector = Collector(env, policy, frames_per_batch=3 * 12, total_frames=-1, auto_register_policy_transforms=True)
    batch = next(iter(collector))
    collector.shutdown(close_env=False)
    assert batch.shape == (3, 12)
    assert batch["next", "done"].any(), "the test needs episode ends inside the batch"
    nv = next_state_values(batch, net.value)
    with torch.no_grad():
        recomputed = net.value(batch["next"].select(*net.value.in_keys, strict=False).clone())[keys.STATE_VALUE]
    done = batch["next", "done"].squeeze(-1)
    cont = ~done
    cont[:, -1] = False
    # continuing steps: the shifted stored value is the trunk's value on the next observation
    torch.testing.assert_close(batch[keys.STATE_VALUE][:, 1:][cont[:, :-1]], recomputed[:, :-1][cont[:, :-1]],
                               rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(nv[cont], recomputed[cont], rtol=1e-5, atol=1e-6)
    last = ~batch["next", "terminated"][:, -1].squeeze(-1)
    torch.testing.assert_close(nv[:, -1][last], recomputed[:, -1][last], rtol=1e-5, atol=1e-6)
    assert (nv[batch["next", "terminated"].squeeze(-1)] == 0).all()

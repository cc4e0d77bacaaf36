"""The composite loss: shared trunk run once, equal to ClipPPOLoss over the full operators, aux gradients reach the LSTM.

Two module sets are checked: small hand-built modules that follow the
interface (trunk -> LATENT via a torchrl LSTMModule; head-only actor/critic;
linear aux heads), and the project's own ``build_policy`` + aux heads.
"""

from __future__ import annotations

from dataclasses import dataclass

import pytest
import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.envs import Compose, InitTracker, TransformedEnv
from torchrl.modules import LSTMModule, ProbabilisticActor, ValueOperator, set_recurrent_mode
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from falcon import keys
from falcon.errors import FalconInputError
from falcon.losses.aux_proximity import CompassLoss, RiskLoss
from falcon.losses.aux_spm import CountLoss, PositionLoss, TrajectoryLoss
from falcon.losses.socialnav_ppo import SocialNavLoss
from fake_privileged_env import FakePrivilegedEnv

B, T, M, HOR, RES, HID, SECTORS = 3, 10, 4, 3, 16, 16, 8
AUX_NAMES = ("count", "position", "trajectory", "risk", "compass")


@dataclass
class Modules:
    trunk: nn.Module
    lstm_weights: list  # the recurrent core's weight tensors
    actor_head: ProbabilisticActor  # head only
    critic_head: nn.Module  # head only
    policy: ProbabilisticActor  # trunk + actor head
    value: nn.Module  # trunk + critic head
    primer: object
    aux_heads: dict


class _Encoder(nn.Module):
    def __init__(self):
        super().__init__()
        self.depth = nn.Linear(RES * RES, 8)
        self.goal = nn.Linear(3, 4)
        self.action = nn.Embedding(5, 4)

    def forward(self, depth, pointgoal, prev_action):
        return torch.cat([self.depth(depth.flatten(-3)), self.goal(pointgoal), self.action(prev_action)], -1)


class _Reshape(nn.Module):
    def __init__(self, *shape):
        super().__init__()
        self.linear = nn.Linear(HID, int(torch.tensor(shape).prod()))
        self.shape = shape

    def forward(self, latent):
        return self.linear(latent).unflatten(-1, self.shape)


def _probabilistic(module):
    return ProbabilisticActor(
        module,
        in_keys={"logits": keys.LOGITS},
        out_keys=[keys.ACTION],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
        log_prob_key=keys.ACTION_LOG_PROB,
    )


def _toy_modules() -> Modules:
    torch.manual_seed(0)
    lstm = LSTMModule(
        input_size=16, hidden_size=HID, num_layers=2,
        in_keys=["features", "recurrent_state_h", "recurrent_state_c", keys.IS_INIT],
        out_keys=[keys.LATENT, ("next", "recurrent_state_h"), ("next", "recurrent_state_c")],
    )
    trunk = TensorDictSequential(
        TensorDictModule(_Encoder(), in_keys=list(keys.OBSERVATION_KEYS), out_keys=["features"]), lstm
    )
    actor = TensorDictModule(nn.Linear(HID, 4), in_keys=[keys.LATENT], out_keys=[keys.LOGITS])
    critic = ValueOperator(nn.Linear(HID, 1), in_keys=[keys.LATENT], out_keys=[keys.STATE_VALUE])
    aux = {
        "count": TensorDictModule(nn.Linear(HID, M + 1), [keys.LATENT], [keys.AUX_COUNT_LOGITS]),
        "position": TensorDictModule(_Reshape(M, 2), [keys.LATENT], [keys.AUX_HUMAN_POS]),
        "trajectory": TensorDictModule(_Reshape(M, HOR, 2), [keys.LATENT], [keys.AUX_HUMAN_FUTURE]),
        "risk": TensorDictModule(nn.Linear(HID, 1), [keys.LATENT], [keys.AUX_RISK]),
        "compass": TensorDictModule(nn.Linear(HID, SECTORS), [keys.LATENT], [keys.AUX_COMPASS]),
    }
    weights = [p for n, p in lstm.lstm.named_parameters() if "weight" in n]
    return Modules(trunk, weights, _probabilistic(actor), critic, _probabilistic(TensorDictSequential(trunk, actor)),
                   TensorDictSequential(trunk, critic), lstm.make_tensordict_primer(), aux)


def _real_modules(env) -> Modules:
    from falcon.modules.actor_critic import build_policy
    from falcon.modules.aux_heads import build_aux_heads

    torch.manual_seed(0)
    net = build_policy(env.observation_spec, env.action_spec, "tiny", hidden_size=HID)
    heads = build_aux_heads(list(AUX_NAMES), latent_size=HID, max_humans=M, horizon=HOR, num_sectors=SECTORS,
                            hidden_size=8, num_heads=2)
    weights = [p for n, p in net.trunk.lstm.named_parameters() if "weight" in n]
    return Modules(net.trunk, weights, net.actor_head_probabilistic, net.critic_head, net.policy, net.value,
                   net.make_primer(), dict(heads))


def _aux_losses():
    return {"count": CountLoss(), "position": PositionLoss(), "trajectory": TrajectoryLoss(),
            "risk": RiskLoss(), "compass": CompassLoss(num_sectors=SECTORS)}


@pytest.fixture(params=["toy", "real"], scope="module")
def setup(request):
    """(modules, data): a (B, T) rollout with episode ends inside, advantages and value targets from GAE."""
    base = FakePrivilegedEnv(num_envs=B, max_humans=M, horizon=HOR, res=RES, max_steps=4, p_done=0.2, seed=3)
    mods = _toy_modules() if request.param == "toy" else _real_modules(base)
    env = TransformedEnv(base, Compose(InitTracker(), mods.primer))
    with torch.no_grad():
        data = env.rollout(T, mods.policy, break_when_any_done=False)
        gae = GAE.for_recurrent(gamma=0.99, lmbda=0.95, value_network=mods.value, average_gae=False)
        gae(data)
    gen = torch.Generator().manual_seed(1)
    # stale behaviour log-probs, so that ratios differ from 1 and clipping is exercised
    data[keys.ACTION_LOG_PROB] = data[keys.ACTION_LOG_PROB] + 0.3 * torch.randn(data.shape, generator=gen)
    assert data[keys.IS_INIT][:, 1:].any(), "the batch must contain episode starts inside sequences"
    assert data[keys.HUMAN_MASK].any()
    return mods, data


def _loss(mods, **kw):
    aux = {name: (mods.aux_heads[name], loss) for name, loss in _aux_losses().items()}
    return SocialNavLoss(mods.trunk, mods.actor_head, mods.critic_head, aux=aux, **kw)


def _zero_grads(*modules):
    for m in modules:
        for p in m.parameters():
            p.grad = None


def test_outputs_losses_and_detached_diagnostics(setup):
    mods, data = setup
    out = _loss(mods)(data.clone())
    for key in ["loss_objective", "loss_critic", "loss_entropy"] + [f"loss_aux_{n}" for n in AUX_NAMES]:
        assert out[key].requires_grad and torch.isfinite(out[key]), key
    for key in ("entropy", "clip_fraction", "kl_approx", "ESS", "explained_variance", "aux_count_accuracy",
                "aux_position_error", "aux_trajectory_ade", "aux_trajectory_fde", "aux_risk_error", "aux_compass_error"):
        assert not out[key].requires_grad, key
    assert out["clip_fraction"] > 0  # the stale log-probs push some ratios out of [0.8, 1.2]


def test_equals_clip_ppo_over_the_full_operators(setup):
    mods, data = setup
    ours = _loss(mods, beta_main=1.0, value_loss="smooth_l1")  # torchrl's default value loss, the reference's
    reference = ClipPPOLoss(mods.policy, mods.value, clip_epsilon=0.2, critic_coeff=0.5, entropy_coeff=0.01,
                            normalize_advantage=False, functional=False)
    params = list(mods.trunk.parameters()) + list(mods.actor_head.parameters()) + list(mods.critic_head.parameters())
    terms = ("loss_objective", "loss_critic", "loss_entropy")

    _zero_grads(ours)
    out = ours(data.clone())
    sum(out[k] for k in terms).backward()
    grads = [p.grad.clone() for p in params]

    _zero_grads(ours)
    with set_recurrent_mode(True):
        ref = reference(data.clone())
    sum(ref[k] for k in terms).backward()
    for key in terms + ("clip_fraction", "entropy", "kl_approx"):
        assert torch.allclose(out[key], ref[key], atol=1e-6), (key, out[key], ref[key])
    for mine, theirs in zip(grads, (p.grad for p in params), strict=True):
        assert torch.allclose(mine, theirs, atol=1e-6)
    assert any(g.abs().sum() > 0 for g in grads[: len(list(mods.trunk.parameters()))])


def test_clipped_mse_value_loss_is_habitat_baselines(setup):
    """The release's value loss: value_loss_coef · ½ · mean(max((V − R)², (V_clip − R)²)), V clipped around V_old."""
    mods, data = setup
    data = data.clone()
    gen = torch.Generator().manual_seed(2)
    # behaviour values away from the current ones, so that the clip at 0.2 binds for some steps
    data[keys.STATE_VALUE] = data[keys.STATE_VALUE] + 0.5 * torch.randn(data[keys.STATE_VALUE].shape, generator=gen)
    out = _loss(mods, critic_coeff=0.5, clip_epsilon=0.2)(data.clone())  # value_loss="clipped_mse", the default
    with torch.no_grad(), set_recurrent_mode(True):
        value = mods.value(data.clone())[keys.STATE_VALUE]
    old, ret = data[keys.STATE_VALUE], data["value_target"]
    clipped = old + (value - old).clamp(-0.2, 0.2)
    assert not torch.equal(clipped, value), "the clip must bind somewhere"
    expected = 0.5 * 0.5 * torch.max((value - ret) ** 2, (clipped - ret) ** 2).mean()
    assert out["loss_critic"].item() == pytest.approx(expected.item(), rel=1e-5)
    with pytest.raises(FalconInputError, match="loss.value_loss"):
        _loss(mods, value_loss="huber")
    with pytest.raises(FalconInputError, match="value_loss"):
        _loss(mods, loss_critic_type="l1")


def test_beta_weights_scale_the_terms(setup):
    mods, data = setup
    base = _loss(mods, beta_main=1.0, beta_aux=1.0)(data.clone())
    scaled = _loss(mods, beta_main=2.0, beta_aux=0.1)(data.clone())
    for key in ("loss_objective", "loss_critic", "loss_entropy"):
        assert torch.allclose(scaled[key], 2.0 * base[key], atol=1e-6)
    for name in AUX_NAMES:
        assert torch.allclose(scaled[f"loss_aux_{name}"], 0.1 * base[f"loss_aux_{name}"], atol=1e-7)
    assert torch.equal(scaled["aux_position_error"], base["aux_position_error"])  # metrics are not weighted


def test_trunk_runs_once_per_forward(setup):
    mods, data = setup
    calls = []
    handle = mods.trunk.register_forward_hook(lambda *args: calls.append(1))
    try:
        _loss(mods)(data.clone())
        assert len(calls) == 1
        calls.clear()
        with set_recurrent_mode(True):
            ClipPPOLoss(mods.policy, mods.value, functional=False)(data.clone())
        assert len(calls) == 2  # what the shared-trunk trick avoids
    finally:
        handle.remove()


@pytest.mark.parametrize("term", ["loss_objective", "loss_critic"] + [f"loss_aux_{n}" for n in AUX_NAMES])
def test_every_term_has_nonzero_gradient_on_the_lstm_core(setup, term):
    mods, data = setup
    loss = _loss(mods)
    _zero_grads(loss)
    loss(data.clone())[term].backward()
    norms = [w.grad.abs().sum().item() if w.grad is not None else 0.0 for w in mods.lstm_weights]
    assert all(n > 0 for n in norms), (term, norms)


def test_zero_humans_give_finite_zero_masked_aux_losses(setup):
    mods, data = setup
    empty = data.clone()
    empty[keys.HUMAN_MASK] = torch.zeros_like(empty[keys.HUMAN_MASK])
    empty[keys.HUMAN_COUNT] = torch.zeros_like(empty[keys.HUMAN_COUNT])
    empty[keys.HUMAN_POS] = torch.zeros_like(empty[keys.HUMAN_POS])
    empty[keys.HUMAN_FUTURE] = torch.zeros_like(empty[keys.HUMAN_FUTURE])
    loss = _loss(mods)
    out = loss(empty)
    assert out["loss_aux_position"].item() == 0.0 and out["loss_aux_trajectory"].item() == 0.0
    assert all(torch.isfinite(v).all() for v in out.values())
    _zero_grads(loss)
    sum(v for k, v in out.items() if k.startswith("loss_")).backward()
    assert all(torch.isfinite(p.grad).all() for p in loss.parameters() if p.grad is not None)


def test_aux_heads_belong_to_the_loss_not_the_policy(setup):
    mods, _ = setup
    loss = _loss(mods)
    in_loss = {id(p) for p in loss.parameters()}
    in_policy = {id(p) for p in list(mods.policy.parameters()) + list(mods.value.parameters())}
    aux = {id(p) for head in mods.aux_heads.values() for p in head.parameters()}
    assert aux and aux <= in_loss and not aux & in_policy
    assert in_policy <= in_loss  # trunk and heads once, no copies
    assert sum(p.numel() for p in loss.parameters()) == sum(
        p.numel() for p in {id(p): p for p in list(mods.policy.parameters()) + list(mods.value.parameters())}.values()
    ) + sum(p.numel() for head in mods.aux_heads.values() for p in head.parameters())


def test_needs_advantage_and_accepts_remapped_keys(setup):
    mods, data = setup
    loss = _loss(mods)
    with pytest.raises(KeyError, match="GAE.for_recurrent"):
        loss(data.exclude("advantage"))
    renamed = data.clone().rename_key_("advantage", "adv")
    loss.set_keys(advantage="adv")
    assert loss.ppo.tensor_keys.advantage == "adv"
    out = loss(renamed)
    assert torch.allclose(out["loss_objective"], _loss(mods)(data.clone())["loss_objective"])


def test_bad_construction_arguments():
    mods = _toy_modules()
    with pytest.raises(FalconInputError, match="loss.beta_aux"):
        SocialNavLoss(mods.trunk, mods.actor_head, mods.critic_head, beta_aux=-1.0)
    with pytest.raises(FalconInputError, match="aux.count"):
        SocialNavLoss(mods.trunk, mods.actor_head, mods.critic_head, aux={"count": CountLoss()})
    with pytest.raises(FalconInputError, match="loss_aux_count"):
        SocialNavLoss(mods.trunk, mods.actor_head, mods.critic_head,
                      aux={"a": (mods.aux_heads["count"], CountLoss()), "b": (mods.aux_heads["count"], CountLoss())})


def test_without_aux_heads_it_is_plain_ppo(setup):
    mods, data = setup
    loss = SocialNavLoss(mods.trunk, mods.actor_head, mods.critic_head)
    out = loss(data.clone())
    assert sorted(k for k in out.keys() if k.startswith("loss_")) == ["loss_critic", "loss_entropy", "loss_objective"]
    assert not list(loss.aux_heads.parameters())
    assert torch.allclose(out["loss_objective"], _loss(mods)(data.clone())["loss_objective"])

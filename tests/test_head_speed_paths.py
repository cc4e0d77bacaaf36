"""The aux heads' speed paths (aux.packed_episodes, aux.fused_attention) compute what the plain code computes.

Each fast path is compared with its off path on the same module: outputs,
the input's gradient and every parameter's gradient, over batches with
one-step episodes, long ones and single steps; a second test shows the fast
path is the one that ran (one packed LSTM call per layer; no
``nn.MultiheadAttention`` call), a third that the trainer applies the keys.
"""

from __future__ import annotations

import doctest

import pytest
import torch
from fake_socialnav_env import make_fake_env
from trainer_helpers import tiny_config

from falcon.modules import attention, segments, spm_heads
from falcon.modules.attention import EpisodeSelfAttention
from falcon.modules.segments import EpisodeRows
from falcon.modules.sequence_head import EpisodeSequenceHead, set_head_speed_paths
from falcon.trainer.build import build_training

SHAPES = [(False, 1), (True, 1), (True, 2), (False, 2)]  # (bidirectional, lstm_layers): count/position, trajectory


def _batch(seed: int, rows: int = 4, steps: int = 24, p_start: float = 0.3):
    g = torch.Generator().manual_seed(seed)
    is_init = torch.rand(rows, steps, 1, generator=g) < p_start
    is_init[1, :, 0] = True  # a row of one-step episodes
    is_init[2, 1:, 0] = False  # a row that is one long episode
    return torch.randn(rows, steps, 7, generator=g, requires_grad=True), is_init


def _run(head, x, is_init, weights):
    y = head(x, is_init)
    grads = torch.autograd.grad((y * weights).sum(), [x, *head.parameters()])
    return y, grads


def _assert_same(head, x, is_init, **paths):
    """Outputs and gradients with ``paths`` on equal those with them off."""
    torch.manual_seed(3)
    weights = torch.randn(*x.shape[:-1], head.out_features)
    set_head_speed_paths(head, **{k: True for k in paths})
    fast, fast_grads = _run(head, x, is_init, weights)
    set_head_speed_paths(head, **{k: False for k in paths})
    plain, plain_grads = _run(head, x, is_init, weights)
    torch.testing.assert_close(fast, plain, atol=1e-6, rtol=1e-5)
    names = ["input"] + [n for n, _ in head.named_parameters()]
    for name, a, b in zip(names, fast_grads, plain_grads, strict=True):
        torch.testing.assert_close(a, b, atol=1e-6, rtol=1e-4, msg=lambda m, name=name: f"{name}: {m}")


@pytest.mark.parametrize("bidirectional,layers", SHAPES)
@pytest.mark.parametrize("seed", range(2))
def test_packed_episodes_compute_what_padded_segments_compute(bidirectional, layers, seed):
    torch.manual_seed(seed)
    head = EpisodeSequenceHead(7, 5, hidden_size=8, lstm_layers=layers, bidirectional=bidirectional, num_heads=2)
    _assert_same(head, *_batch(seed), packed_episodes=True)


@pytest.mark.parametrize("bidirectional,layers", SHAPES)
def test_fused_attention_computes_what_multihead_attention_computes(bidirectional, layers):
    torch.manual_seed(1)
    head = EpisodeSequenceHead(7, 5, hidden_size=8, lstm_layers=layers, bidirectional=bidirectional, num_heads=2)
    for packed in (True, False):
        set_head_speed_paths(head, packed_episodes=packed)
        _assert_same(head, *_batch(5), fused_attention=True)


@pytest.mark.parametrize("bidirectional,layers", SHAPES)
def test_both_paths_on_compute_what_both_off_compute_also_for_single_steps(bidirectional, layers):
    torch.manual_seed(2)
    head = EpisodeSequenceHead(7, 5, hidden_size=8, lstm_layers=layers, bidirectional=bidirectional, num_heads=2)
    _assert_same(head, *_batch(6, rows=3, steps=40, p_start=0.05), packed_episodes=True, fused_attention=True)
    single = torch.randn(6, 7, requires_grad=True)  # (B, F): a batch of one-step episodes
    _assert_same(head, single, torch.ones(6, 1, dtype=torch.bool), packed_episodes=True, fused_attention=True)


def test_a_reset_step_zeroes_the_state_and_stops_the_gradient():
    torch.manual_seed(0)
    head = EpisodeSequenceHead(3, 2, hidden_size=4, lstm_layers=2, bidirectional=True, num_heads=2)
    x = torch.randn(1, 6, 3, requires_grad=True)
    is_init = torch.tensor([[True, False, False, True, False, False]])
    rows = EpisodeRows.from_is_init(is_init)
    h = head._packed_lstm(rows.pack(x))  # (1, 7, 8): episode, reset step, episode
    assert rows.reset[0].tolist() == [False, False, False, True, False, False, False]
    assert torch.equal(h[0, 3], torch.zeros(8))  # exactly zero in both directions
    (grad,) = torch.autograd.grad(rows.unpack(h)[0, 3:].sum(), x)  # the second episode's outputs
    assert torch.equal(grad[0, :3], torch.zeros(3, 3)) and (grad[0, 3:].abs().sum(-1) > 0).all()
    # and the second episode's outputs are those of the episode alone
    alone = head._packed_lstm(EpisodeRows.from_is_init(is_init[:, 3:]).pack(x[:, 3:]))
    torch.testing.assert_close(h[0, 4:], alone[0], atol=1e-6, rtol=0)


def test_the_fast_paths_are_the_ones_that_run():
    torch.manual_seed(0)
    head = EpisodeSequenceHead(7, 5, hidden_size=8, lstm_layers=2, bidirectional=True, num_heads=2)
    x, is_init = _batch(0)
    packed_inputs, attention_calls = [], []
    hooks = [r.register_forward_hook(lambda m, inp, out: packed_inputs.append(tuple(inp[0].shape)))
             for r in head._packed_runners]
    hooks.append(head.attention.attn.register_forward_hook(lambda m, inp, out: attention_calls.append(1)))
    try:
        head(x, is_init)
        resets = int(is_init[:, 1:].sum(1).max())  # the fullest row: its steps + one reset per later episode
        assert packed_inputs == [(4, 24 + resets, 8), (4, 24 + resets, 17)]  # one call per layer, whole rows
        assert attention_calls == []  # scaled_dot_product_attention, not nn.MultiheadAttention
        set_head_speed_paths(head, packed_episodes=False, fused_attention=False)
        head(x, is_init)
        assert len(packed_inputs) == 2 and attention_calls == [1]
    finally:
        for h in hooks:
            h.remove()


def test_the_fast_paths_keep_the_state_dict():
    """Neither path adds a parameter or buffer: checkpoints of either load into the other."""
    torch.manual_seed(0)
    head = EpisodeSequenceHead(7, 5, hidden_size=8, lstm_layers=2, bidirectional=True, num_heads=2)
    assert sorted(head.state_dict()) == sorted(
        [f"lstm.{w}_l{i}{s}" for w in ("weight_ih", "weight_hh", "bias_ih", "bias_hh") for i in (0, 1)
         for s in ("", "_reverse")]
        + ["attention.attn.in_proj_weight", "attention.attn.in_proj_bias", "attention.attn.out_proj.weight",
           "attention.attn.out_proj.bias", "norm.weight", "norm.bias", "mlp.0.weight", "mlp.0.bias", "mlp.2.weight",
           "mlp.2.bias"])
    other = EpisodeSequenceHead(7, 5, hidden_size=8, lstm_layers=2, bidirectional=True, num_heads=2)
    set_head_speed_paths(other, packed_episodes=False, fused_attention=False)
    other.load_state_dict(head.state_dict())
    x, is_init = _batch(1)
    torch.testing.assert_close(other(x, is_init), head(x, is_init), atol=1e-6, rtol=1e-5)


def _flags(parts):
    heads = [m for m in parts.aux_heads.modules() if isinstance(m, EpisodeSequenceHead)]
    attention = [m for m in parts.aux_heads.modules() if isinstance(m, EpisodeSelfAttention)]
    assert heads and attention
    return {m.packed_episodes for m in heads}, {m.fused for m in attention}


def test_the_trainer_turns_the_head_paths_on_by_default_and_off_by_their_keys():
    cfg = tiny_config("speed", heads=("count", "position", "trajectory"))
    assert _flags(build_training(cfg, make_fake_env)) == ({True}, {True})
    cfg.aux.packed_episodes = cfg.aux.fused_attention = False
    assert _flags(build_training(cfg, make_fake_env)) == ({False}, {False})


@pytest.mark.parametrize("module", [attention, segments, spm_heads], ids=lambda m: m.__name__)
def test_the_docstring_examples_run(module):
    result = doctest.testmod(module)
    assert result.attempted > 0 and result.failed == 0

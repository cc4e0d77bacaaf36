"""The trunk's segment LSTM (model.segment_lstm) gives torchrl's recurrent-mode latent and gradients, in fused calls."""

from __future__ import annotations

import pytest
import torch
from torch import nn
from torchrl.modules import set_recurrent_mode

from falcon import keys
from falcon.modules.recurrent_core import RECURRENT_STATE_C, RECURRENT_STATE_H, RecurrentTrunk, set_segment_lstm
from falcon.modules.segment_lstm import lstm_over_segments
from falcon.modules.variants import get_variant
from policy_specs import observations, single_thread  # noqa: F401 (autouse fixture)

SIZE = 40


@pytest.fixture(scope="module")
def trunk():
    torch.manual_seed(0)
    return RecurrentTrunk(get_variant("tiny", hidden_size=16), (1, SIZE, SIZE))


def _batch(shape: tuple[int, ...], p_start: float, seed: int):
    """Sequences with episode starts inside them and random stored states everywhere, is_init steps included."""
    g = torch.Generator().manual_seed(seed)
    td = observations(shape, SIZE, g)
    is_init = torch.rand(*shape, 1, generator=g) < p_start
    td.set(keys.IS_INIT, is_init)
    for key in (RECURRENT_STATE_H, RECURRENT_STATE_C):
        td.set(key, torch.randn(*shape, 2, 16, generator=g))  # nonzero at is_init too: each segment uses its own
    return td


def _latent_and_grads(trunk: RecurrentTrunk, td, on: bool, weight: torch.Tensor):
    set_segment_lstm(trunk, on)
    trunk.zero_grad(set_to_none=True)
    try:
        with set_recurrent_mode(True):
            latent = trunk(td.clone())[keys.LATENT]
    finally:
        set_segment_lstm(trunk, True)
    (latent * weight).sum().backward()
    return latent.detach(), {n: p.grad.clone() for n, p in trunk.named_parameters() if p.grad is not None}


@pytest.mark.parametrize("shape,p_start", [((4, 30), 0.0), ((4, 30), 0.3), ((6, 50), 0.05), ((30,), 0.2),
                                           ((2, 3, 12), 0.25)])
def test_segment_lstm_equals_torchrl_recurrent_mode(trunk, shape, p_start):
    td = _batch(shape, p_start, seed=len(shape) * 100 + int(p_start * 100))
    if p_start > 0.1:
        assert td[keys.IS_INIT].reshape(-1, shape[-1])[:, 1:].any(), "episode starts must fall inside sequences"
    weight = torch.randn(*shape, 16, generator=torch.Generator().manual_seed(1))
    on, grads_on = _latent_and_grads(trunk, td, True, weight)
    off, grads_off = _latent_and_grads(trunk, td, False, weight)
    assert on.shape == (*shape, 16)
    torch.testing.assert_close(on, off, atol=1e-5, rtol=1e-5)
    assert grads_on.keys() == grads_off.keys() and any("lstm" in n for n in grads_on)
    for name in grads_on:
        torch.testing.assert_close(grads_on[name], grads_off[name], atol=1e-5, rtol=1e-4, msg=name)


def _calls(lstm: nn.LSTM, fn):
    seen = []
    hook = lstm.register_forward_hook(lambda mod, inp, out: seen.append(inp[0]))
    try:
        return fn(), seen
    finally:
        hook.remove()


def test_one_fused_call_per_length_group_from_each_segments_first_state():
    torch.manual_seed(0)
    lstm = nn.LSTM(5, 7, num_layers=2, batch_first=True)
    x = torch.randn(2, 20, 5)
    is_init = torch.zeros(2, 20, dtype=torch.bool)
    is_init[0, [3, 5, 12]] = True  # segments of 3, 2, 7, 8 steps beside a whole row of 20
    h, c = torch.randn(2, 20, 2, 7), torch.randn(2, 20, 2, 7)
    out, calls = _calls(lstm, lambda: lstm_over_segments(lstm, x, is_init, h, c))
    assert all(isinstance(t, torch.Tensor) for t in calls)  # padded tensors, not PackedSequences
    assert sorted(tuple(t.shape[:2]) for t in calls) == [(1, 2), (1, 3), (1, 20), (2, 8)]  # groups 2 | 3 | 5-8 | 20
    for row, start, stop in [(0, 0, 3), (0, 3, 5), (0, 5, 12), (0, 12, 20), (1, 0, 20)]:  # each segment alone
        state = (h[row, start].unsqueeze(1).contiguous(), c[row, start].unsqueeze(1).contiguous())
        alone = lstm(x[row:row + 1, start:stop], state)[0][0]
        torch.testing.assert_close(out[row, start:stop], alone, atol=1e-6, rtol=1e-5)


def test_segment_lstm_refuses_what_it_cannot_run():
    x, is_init, h = torch.zeros(1, 4, 3), torch.ones(1, 4, dtype=torch.bool), torch.zeros(1, 4, 1, 2)
    for lstm in (nn.LSTM(3, 2, bidirectional=True, batch_first=True), nn.LSTM(3, 2)):
        with pytest.raises(ValueError, match="batch-first, unidirectional"):
            lstm_over_segments(lstm, x, is_init, h, h)

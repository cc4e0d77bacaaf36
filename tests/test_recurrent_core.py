"""The recurrent trunk in sequence mode equals a step-by-step loop that resets at episode starts.

Oracle test in the style of habitat-lab's ``test_rnn_state_encoder.py``: a
stream of steps with episode starts is run one step at a time, storing the
recurrent state each step received exactly as a collector with the LSTM's
primer does (zeros at an episode start). The same stream, cut into ``(B, T)``
sequences with the stored state at their first step, runs in recurrent mode;
the latents must match for every sequence length and episode layout.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.modules import set_recurrent_mode

from falcon import keys
from falcon.modules.recurrent_core import RECURRENT_STATE_C, RECURRENT_STATE_H, RecurrentTrunk
from falcon.modules.variants import get_variant
from policy_specs import observations, single_thread  # noqa: F401 (autouse fixture)

SIZE = 40


def _stream(trunk: RecurrentTrunk, envs: int, steps: int, p_start: float, seed: int):
    """Runs ``steps`` single steps; returns the (envs, steps) inputs with stored states, and the latents."""
    g = torch.Generator().manual_seed(seed)
    obs = observations((envs, steps), SIZE, g)
    is_init = torch.rand(envs, steps, 1, generator=g) < p_start
    is_init[:, 0] = True
    layers, hidden = trunk.variant.lstm_layers, trunk.hidden_size
    h = torch.randn(envs, layers, hidden, generator=g)  # garbage from a previous episode: must be ignored
    c = torch.randn(envs, layers, hidden, generator=g)
    stored_h, stored_c, latents = [], [], []
    with torch.no_grad():
        for t in range(steps):
            start = is_init[:, t, :, None]
            h, c = torch.where(start, 0.0, h), torch.where(start, 0.0, c)  # what the primer writes on reset
            td = obs[:, t].clone()
            td.update({keys.IS_INIT: is_init[:, t], RECURRENT_STATE_H: h, RECURRENT_STATE_C: c})
            stored_h.append(h)
            stored_c.append(c)
            trunk(td)
            latents.append(td[keys.LATENT])
            h, c = td["next", RECURRENT_STATE_H], td["next", RECURRENT_STATE_C]
    data = obs.clone()
    data.update({keys.IS_INIT: is_init, RECURRENT_STATE_H: torch.stack(stored_h, 1), RECURRENT_STATE_C: torch.stack(stored_c, 1)})
    return data, torch.stack(latents, 1)


def _chunks(data: TensorDict, seq_len: int) -> TensorDict:
    """(E, S) -> (E * S / T, T), env-major, as a recurrent minibatch of whole sequences."""
    envs, steps = data.batch_size
    return data.reshape(envs, steps // seq_len, seq_len).reshape(-1, seq_len)


@pytest.fixture(scope="module")
def tiny_trunk():
    torch.manual_seed(0)
    return RecurrentTrunk(get_variant("tiny", hidden_size=32), (1, SIZE, SIZE))


@pytest.fixture(scope="module")
def streams(tiny_trunk):
    """One step-by-step stream per episode layout, shared by every sequence length."""
    return {(p, seed): _stream(tiny_trunk, envs=3, steps=40, p_start=p, seed=seed) for p, seed in [(0.0, 0), (0.12, 1), (0.4, 2)]}


@pytest.mark.parametrize("seq_len", [1, 2, 5, 8, 40])
@pytest.mark.parametrize("p_start,seed", [(0.0, 0), (0.12, 1), (0.4, 2)])
def test_sequence_mode_equals_step_loop(tiny_trunk, streams, seq_len, p_start, seed):
    data, expected = streams[(p_start, seed)]
    seqs = _chunks(data, seq_len)
    if p_start > 0 and seq_len >= 5:
        assert seqs[keys.IS_INIT][:, 1:].any(), "the layout must put episode starts inside sequences"
    with torch.no_grad(), set_recurrent_mode(True):
        out = tiny_trunk(seqs.clone())
    got = out[keys.LATENT].reshape(3, 40, -1)
    torch.testing.assert_close(got, expected, atol=1e-5, rtol=0)


def test_sequence_mode_resnet_trunk():
    torch.manual_seed(1)
    trunk = RecurrentTrunk(get_variant("falcon_mini", hidden_size=32), (1, SIZE, SIZE))
    data, expected = _stream(trunk, envs=2, steps=12, p_start=0.25, seed=3)
    with torch.no_grad(), set_recurrent_mode(True):
        got = trunk(_chunks(data, 6))[keys.LATENT].reshape(2, 12, -1)
    torch.testing.assert_close(got, expected, atol=1e-5, rtol=0)


def test_step_mode_ignores_stale_state_at_episode_start(tiny_trunk):
    g = torch.Generator().manual_seed(5)
    td = observations((4,), SIZE, g)
    td[keys.IS_INIT] = torch.tensor([[True], [False], [True], [False]])
    td[RECURRENT_STATE_H] = torch.randn(4, 2, 32, generator=g)
    td[RECURRENT_STATE_C] = torch.randn(4, 2, 32, generator=g)
    zeroed = td.clone()
    zeroed[RECURRENT_STATE_H][[0, 2]] = 0.0
    zeroed[RECURRENT_STATE_C][[0, 2]] = 0.0
    with torch.no_grad():
        a, b = tiny_trunk(td.clone())[keys.LATENT], tiny_trunk(zeroed)[keys.LATENT]
    torch.testing.assert_close(a[[0, 2]], b[[0, 2]])  # stale state at an episode start is ignored
    torch.testing.assert_close(a[[1, 3]], b[[1, 3]])
    fresh = td.clone()
    fresh[RECURRENT_STATE_H][[1, 3]] = 0.0
    assert not torch.allclose(tiny_trunk(fresh)[keys.LATENT][[1, 3]], a[[1, 3]])  # mid-episode state is used


def test_trunk_keys_and_outputs(tiny_trunk):
    assert all(k[0] != keys.PRIVILEGED for k in tiny_trunk.in_keys if isinstance(k, tuple))
    assert set(tiny_trunk.in_keys) >= set(keys.OBSERVATION_KEYS) | {keys.IS_INIT}
    g = torch.Generator().manual_seed(0)
    td = observations((3,), SIZE, g).set(keys.IS_INIT, torch.ones(3, 1, dtype=torch.bool))
    out = tiny_trunk(td)
    assert out[keys.LATENT].shape == (3, 32)
    assert out["next", RECURRENT_STATE_H].shape == (3, 2, 32)
    assert "_trunk" not in out.keys()  # the encoder features are not left behind
    primer = tiny_trunk.make_primer()
    assert primer.primers[RECURRENT_STATE_H].shape[-2:] == (2, 32)


def test_sequence_mode_gradient_reaches_encoders(tiny_trunk):
    data, _ = _stream(tiny_trunk, envs=2, steps=8, p_start=0.2, seed=4)
    tiny_trunk.zero_grad()
    with set_recurrent_mode(True):
        tiny_trunk(data)[keys.LATENT].square().sum().backward()
    enc = tiny_trunk.encoder
    for module in (enc.depth_encoder, enc.goal_encoder, enc.action_embedding, tiny_trunk.lstm):
        assert sum(p.grad.abs().sum() for p in module.parameters() if p.grad is not None) > 0

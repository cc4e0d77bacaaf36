"""SPM (count, position, trajectory) and Proximity (risk, compass) heads: shapes and episode masking.

The masking tests change every input of the other episodes of a sequence
(previous and next, same row and other rows) and require this episode's
outputs to stay the same, for every head; a control shows the outputs do
depend on this episode's own inputs.
"""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from falcon import keys
from falcon.errors import FalconInputError
from falcon.modules.aux_heads import AUX_HEAD_NAMES, build_aux_heads
from falcon.modules.segments import EpisodeSegments
from policy_specs import H, M, single_thread  # noqa: F401 (autouse fixture)

LATENT, B, T, S = 24, 2, 12, 8
OUT_KEYS = {
    "count": keys.AUX_COUNT_LOGITS,
    "position": keys.AUX_HUMAN_POS,
    "trajectory": keys.AUX_HUMAN_FUTURE,
    "risk": keys.AUX_RISK,
    "compass": keys.AUX_COMPASS,
}
OUT_SHAPES = {"count": (M + 1,), "position": (M, 2), "trajectory": (M, H, 2), "risk": (1,), "compass": (S,)}
EPISODE = slice(4, 9)  # row 0 holds episodes [0, 4), [4, 9), [9, 12)


@pytest.fixture(scope="module")
def heads():
    torch.manual_seed(0)
    return build_aux_heads(AUX_HEAD_NAMES, LATENT, max_humans=M, horizon=H, num_sectors=S, hidden_size=16, num_heads=2)


def _td(seed: int, batch=(B, T)) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    count = torch.randint(0, M + 1, (*batch, 1), generator=g)
    td = TensorDict(
        {
            keys.LATENT: torch.randn(*batch, LATENT, generator=g),
            keys.IS_INIT: torch.zeros(*batch, 1, dtype=torch.bool),
        },
        batch_size=batch,
    )
    td.set(keys.HUMAN_COUNT, count)
    td.set(keys.HUMAN_POS, torch.randn(*batch, M, 2, generator=g))
    if len(batch) == 2:
        td[keys.IS_INIT][0, [0, 4, 9]] = True
        td[keys.IS_INIT][1, [0, 7]] = True
    return td


def _outside(td: TensorDict, seed: int) -> TensorDict:
    """A copy with every input changed except row 0's episode [4, 9)."""
    other = _td(seed + 100)
    keep = torch.zeros(B, T, dtype=torch.bool)
    keep[0, EPISODE] = True
    out = td.clone()
    for key in (keys.LATENT, keys.HUMAN_COUNT, keys.HUMAN_POS):
        mask = keep.reshape(B, T, *[1] * (td.get(key).dim() - 2))
        out.set(key, torch.where(mask, td.get(key), other.get(key)))
    return out


@pytest.mark.parametrize("name", AUX_HEAD_NAMES)
def test_shapes_sequence_and_single_step(heads, name):
    head, key = heads[name], OUT_KEYS[name]
    seq = head(_td(0))
    assert seq[key].shape == (B, T, *OUT_SHAPES[name])
    step = _td(1, batch=(5,))
    out = head(step.clone())[key]
    assert out.shape == (5, *OUT_SHAPES[name])
    # a (B,) batch of single steps is a batch of T = 1 episodes
    as_seq = head(step.unsqueeze(1).clone())[key].squeeze(1)
    torch.testing.assert_close(out, as_seq)


@pytest.mark.parametrize("mode", ["train", "eval"])  # eval + no_grad takes MultiheadAttention's fast path
@pytest.mark.parametrize("name", AUX_HEAD_NAMES)
def test_other_episodes_do_not_change_this_episodes_outputs(heads, name, mode):
    head, key = heads[name], OUT_KEYS[name]
    head.train(mode == "train")
    td = _td(2)
    with torch.no_grad():
        ref = head(td.clone())[key][0, EPISODE]
        changed = head(_outside(td, 3))[key][0, EPISODE]
        alone = head(td[0:1, EPISODE].clone())[key][0]  # the episode on its own, in a batch of one
    torch.testing.assert_close(changed, ref, atol=1e-6, rtol=0)
    torch.testing.assert_close(alone, ref, atol=1e-5, rtol=0)
    # control: changing this episode's own latent at its 2nd step does change its outputs
    inside = td.clone()
    inside[keys.LATENT][0, 5] += 1.0
    with torch.no_grad():
        moved = head(inside)[key][0, EPISODE]
    head.train()
    assert not torch.allclose(moved, ref, atol=1e-4)


@pytest.mark.parametrize("name", AUX_HEAD_NAMES)
def test_gradient_stays_inside_the_episode(heads, name):
    head, key = heads[name], OUT_KEYS[name]
    td = _td(4)
    latent = td[keys.LATENT].clone().requires_grad_(True)
    td.set(keys.LATENT, latent)
    head(td)[key][0, EPISODE].sum().backward()
    grad = latent.grad.abs().sum(-1)
    assert (grad[0, EPISODE] > 0).all()
    outside = torch.ones(B, T, dtype=torch.bool)
    outside[0, EPISODE] = False
    assert (grad[outside] == 0).all()


@pytest.mark.parametrize("name", ["count", "position", "risk", "compass"])
def test_unidirectional_heads_are_causal(heads, name):
    head, key = heads[name], OUT_KEYS[name]
    td = _td(5)
    later = td.clone()
    later[keys.LATENT][0, 7] += 1.0
    with torch.no_grad():
        a, b = head(td)[key][0], head(later)[key][0]
    torch.testing.assert_close(b[4:7], a[4:7], atol=1e-6, rtol=0)
    assert not torch.allclose(b[7], a[7], atol=1e-4)


def test_trajectory_head_reads_its_whole_episode(heads):
    """Bidirectional (SPEC §6): a later step of the same episode informs an earlier output."""
    head = heads["trajectory"]
    td = _td(6)
    later = td.clone()
    later[keys.LATENT][0, 7] += 1.0
    with torch.no_grad():
        a, b = head(td)[keys.AUX_HUMAN_FUTURE][0, 4], head(later)[keys.AUX_HUMAN_FUTURE][0, 4]
    assert not torch.allclose(a, b, atol=1e-4)


def test_trajectory_is_offset_from_current_positions(heads):
    head = heads["trajectory"].module
    torch.manual_seed(0)
    for p in head.body.mlp[-1].parameters():  # zero offsets: the prediction is "stay where you are"
        p.data.zero_()
    td = _td(7)
    out = heads["trajectory"](td)[keys.AUX_HUMAN_FUTURE]
    torch.testing.assert_close(out, td[keys.HUMAN_POS].unsqueeze(-2).expand_as(out))


def _random_segments(seed: int, rows: int, steps: int, p_start: float):
    """Random episode starts over ``(rows, steps)``, their segments and a ``(rows, steps, 3)`` input."""
    g = torch.Generator().manual_seed(seed)
    is_init = torch.rand(rows, steps, generator=g) < p_start
    return is_init, EpisodeSegments.from_is_init(is_init), torch.randn(rows, steps, 3, generator=g)


@pytest.mark.parametrize("seed", range(5))
def test_segments_roundtrip(seed):
    is_init, seg, x = _random_segments(seed, 4, 9, 0.3)
    groups = seg.groups(by_length=False)
    torch.testing.assert_close(groups.unpad(groups.pad(x)), x)
    assert int(seg.lengths.sum()) == 4 * 9
    assert seg.num_segments == int(is_init[:, 1:].sum()) + 4
    assert int((groups.gather < 4 * 9).sum()) == 4 * 9  # real slots; the rest is padding
    # two steps share a segment exactly when they are in the same row and no episode starts between them
    same = seg.segment[:, :, None] == seg.segment[:, None, :]
    starts = is_init.clone()
    starts[:, 0] = True
    episode = starts.long().cumsum(1)
    torch.testing.assert_close(same, episode[:, :, None] == episode[:, None, :])


def test_one_step_episodes_give_finite_outputs(heads):
    td = _td(8)
    td[keys.IS_INIT][:] = True  # every step its own episode: attention over a single key
    for name in AUX_HEAD_NAMES:
        assert torch.isfinite(heads[name](td.clone())[OUT_KEYS[name]]).all()


def test_bad_head_config_raises():
    with pytest.raises(FalconInputError, match="accepted"):
        build_aux_heads(["count", "crystal_ball"], LATENT)
    with pytest.raises(FalconInputError, match="num_heads"):
        build_aux_heads(["count"], LATENT, hidden_size=10, num_heads=4)


@pytest.mark.parametrize("bidirectional,layers", [(False, 1), (True, 1), (True, 2)])
def test_sequence_head_lstm_matches_torch_lstm_per_episode(bidirectional, layers):
    """The unpacked LSTM path equals ``nn.LSTM`` run on each episode segment alone (values and gradients)."""
    from falcon.modules.sequence_head import EpisodeSequenceHead

    torch.manual_seed(0)
    head = EpisodeSequenceHead(5, 3, hidden_size=4, lstm_layers=layers, bidirectional=bidirectional, num_heads=2)
    x = torch.randn(3, 9, 5, requires_grad=True)
    is_init = torch.zeros(3, 9, dtype=torch.bool)
    is_init[0, 4] = is_init[1, 1] = is_init[1, 7] = True  # segments of 4+5, 1+6+2 and 9 steps
    seg = EpisodeSegments.from_is_init(is_init)
    (padded,) = seg.groups(by_length=False).pad(x)
    got = head._bidirectional(padded, seg.lengths) if bidirectional else head.lstm(padded)[0]
    for n, length in enumerate(seg.lengths.tolist()):
        ref = head.lstm(padded[n:n + 1, :length])[0][0]  # the segment alone, no padding
        assert torch.allclose(got[n, :length], ref, atol=1e-6), (n, length)
    valid = torch.arange(padded.shape[1])[None, :] < seg.lengths[:, None]
    weights = torch.randn_like(got) * valid[..., None]
    (g_got,) = torch.autograd.grad((got * weights).sum(), [head.lstm.weight_hh_l0])
    ref_total = sum((head.lstm(padded[n:n + 1, :k])[0][0] * weights[n, :k]).sum()
                    for n, k in enumerate(seg.lengths.tolist()))
    (g_ref,) = torch.autograd.grad(ref_total, [head.lstm.weight_hh_l0])
    assert torch.allclose(g_got, g_ref, atol=1e-5)
    assert not any(name.startswith("_layer_runners") for name, _ in head.named_parameters())


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("by_length", [True, False])
def test_padded_groups_cover_every_step_once_with_bounded_padding(seed, by_length):
    _, seg, x = _random_segments(seed, 5, 40, 0.25)
    groups = seg.groups(by_length)
    real = groups.gather[groups.gather < 5 * 40]
    assert torch.equal(real.sort().values, torch.arange(5 * 40))  # every step in exactly one padded slot
    assert torch.equal(groups.gather[groups.scatter], torch.arange(5 * 40))  # and the scatter finds it there
    assert torch.equal(torch.cat(groups.ids).sort().values, torch.arange(seg.num_segments))
    padded = groups.pad(x)
    for part, (n, length), lengths, ids in zip(padded, groups.shapes, groups.lengths, groups.ids, strict=True):
        assert part.shape == (n, length, 3) and torch.equal(lengths, seg.lengths[ids])
        if by_length:
            assert length < 2 * int(lengths.min()) or length == 1
        for row, k in zip(part, lengths.tolist(), strict=True):
            assert not row[k:].any()  # zeros after the segment's end
    assert len(padded) == 1 or by_length
    torch.testing.assert_close(groups.unpad(padded), x)
    # each segment's padded row holds its own steps in order
    for part, lengths, ids in zip(padded, groups.lengths, groups.ids, strict=True):
        for row, k, s in zip(part, lengths.tolist(), ids.tolist(), strict=True):
            torch.testing.assert_close(row[:k], x[seg.segment == s])


@pytest.mark.parametrize("bidirectional", [False, True])
def test_sequence_head_length_groups_equal_one_padded_batch(bidirectional):
    """Grouping segments by length changes the cost, not the result: same outputs and gradients as padding all to the longest."""
    from falcon.modules.sequence_head import EpisodeSequenceHead

    torch.manual_seed(1)
    head = EpisodeSequenceHead(5, 3, hidden_size=8, lstm_layers=2 if bidirectional else 1,
                               bidirectional=bidirectional, num_heads=2)
    head.packed_episodes = False  # the padded-segment path, where length grouping applies
    x = torch.randn(4, 30, 5, requires_grad=True)
    is_init = torch.rand(4, 30) < 0.3
    is_init[0, 1:] = False  # one 30-step episode beside many short ones
    seg = EpisodeSegments.from_is_init(is_init)
    assert len(seg.groups().shapes) > 2
    got = head(x, is_init)
    head.group_by_length = False
    ref = head(x, is_init)  # one group, padded to the longest segment
    torch.testing.assert_close(got, ref, atol=1e-6, rtol=1e-5)
    w = torch.randn_like(got)
    g_got = torch.autograd.grad((got * w).sum(), [x, head.lstm.weight_ih_l0])
    g_ref = torch.autograd.grad((ref * w).sum(), [x, head.lstm.weight_ih_l0])
    for a, b in zip(g_got, g_ref):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4)

"""Auxiliary losses (SPEC §6, §9) against hand-computed values, masks and edge cases."""

from __future__ import annotations

import doctest
import math

import pytest
import torch
from tensordict import TensorDict

import falcon.losses.aux_proximity as aux_proximity
import falcon.losses.aux_spm as aux_spm
from falcon import keys
from falcon.errors import FalconInputError
from falcon.losses.aux_proximity import CompassLoss, RiskLoss, compass_target, risk_target
from falcon.losses.aux_spm import CountLoss, PositionLoss, TrajectoryLoss

M, H = 3, 2


@pytest.mark.parametrize("module", [aux_spm, aux_proximity])
def test_docstring_examples_run(module):
    result = doctest.testmod(module, raise_on_error=False)
    assert result.attempted > 0 and result.failed == 0


def _humans(batch, present):
    """(batch..., M) mask with the first ``present[i]`` humans present per flattened row."""
    counts = torch.tensor(present).reshape(*batch, 1)
    return counts, torch.arange(M) < counts


def test_count_cross_entropy_and_accuracy_on_sequences():
    torch.manual_seed(0)
    logits = torch.randn(2, 3, M + 1, requires_grad=True)
    count, _ = _humans((2, 3), [0, 1, 2, 3, 3, 1])
    out = CountLoss()(TensorDict({keys.AUX_COUNT_LOGITS: logits, keys.HUMAN_COUNT: count}, [2, 3]))
    logp = torch.log_softmax(logits.detach(), -1).reshape(6, M + 1)
    expected = -logp[torch.arange(6), count.reshape(6)].mean()
    assert torch.allclose(out["loss_aux_count"], expected, atol=1e-6)
    acc = (logits.detach().argmax(-1) == count.squeeze(-1)).float().mean()
    assert out["aux_count_accuracy"].item() == pytest.approx(acc.item())
    assert out["loss_aux_count"].requires_grad and not out["aux_count_accuracy"].requires_grad


def test_position_loss_is_the_papers_sum_over_coordinates_mean_over_present_humans():
    pred = torch.zeros(1, 2, M, 2)
    target = torch.zeros(1, 2, M, 2)
    pred[0, 0, 0] = torch.tensor([1.0, 0.0])  # present: sq error 1, distance 1 m
    pred[0, 1, 1] = torch.tensor([0.0, 2.0])  # present: sq error 4, distance 2 m
    pred[0, 1, 2] = torch.tensor([100.0, 100.0])  # absent: ignored
    mask = torch.tensor([[[True, False, False], [True, True, False]]])  # 3 human-steps present
    out = PositionLoss()(TensorDict({keys.AUX_HUMAN_POS: pred, keys.HUMAN_POS: target, keys.HUMAN_MASK: mask}, [1, 2]))
    # (1/|M|) Σ ||p̂ - p||²: summed over x and y, averaged over the 3 present human-steps
    assert out["loss_aux_position"].item() == pytest.approx((1 + 0 + 4) / 3)
    assert out["aux_position_error"].item() == pytest.approx((1 + 0 + 2) / 3)
    assert out["aux_position_humans"].item() == 3


def test_trajectory_loss_sums_coordinates_and_future_steps_ade_fde():
    pred = torch.zeros(2, M, H, 2)
    target = torch.zeros(2, M, H, 2)
    pred[0, 0, 0] = torch.tensor([3.0, 4.0])  # 5 m at t+1
    pred[1, 2, 1] = torch.tensor([0.0, 1.0])  # 1 m at t+2 (final)
    pred[1, 1] = 50.0  # absent human: ignored
    mask = torch.tensor([[True, False, False], [True, False, True]])  # 3 humans present
    out = TrajectoryLoss()(TensorDict({keys.AUX_HUMAN_FUTURE: pred, keys.HUMAN_FUTURE: target, keys.HUMAN_MASK: mask}, [2]))
    # summed over x, y and the H future steps, averaged over the 3 present humans
    assert out["loss_aux_trajectory"].item() == pytest.approx((25 + 1) / 3)
    assert out["aux_trajectory_ade"].item() == pytest.approx((5 + 1) / (3 * H))
    assert out["aux_trajectory_fde"].item() == pytest.approx(1 / 3)


def _spm_batch(present: bool):
    torch.manual_seed(1)
    B, T = 2, 4
    mask = torch.full((B, T, M), present)
    td = TensorDict(
        {
            keys.AUX_COUNT_LOGITS: torch.randn(B, T, M + 1, requires_grad=True),
            keys.AUX_HUMAN_POS: torch.randn(B, T, M, 2, requires_grad=True),
            keys.AUX_HUMAN_FUTURE: torch.randn(B, T, M, H, 2, requires_grad=True),
            keys.AUX_RISK: torch.randn(B, T, 1, requires_grad=True),
            keys.AUX_COMPASS: torch.randn(B, T, 8, requires_grad=True),
            keys.HUMAN_COUNT: mask.sum(-1, keepdim=True),
            keys.HUMAN_MASK: mask,
            # absent humans may hold anything, even NaN: it must never leak into a loss
            keys.HUMAN_POS: torch.where(mask.unsqueeze(-1), torch.randn(B, T, M, 2), float("nan")),
            keys.HUMAN_FUTURE: torch.where(mask[..., None, None], torch.randn(B, T, M, H, 2), float("nan")),
        },
        [B, T],
    )
    return td


def test_zero_humans_give_finite_zero_masked_losses_that_backpropagate():
    td = _spm_batch(present=False)
    for loss in (PositionLoss(), TrajectoryLoss()):
        out = loss(td)
        value = out[loss.loss_key]
        assert value.item() == 0.0 and value.requires_grad
        value.backward()
    for key in (keys.AUX_HUMAN_POS, keys.AUX_HUMAN_FUTURE):
        grad = td[key].grad
        assert grad is not None and torch.isfinite(grad).all() and grad.abs().sum() == 0
    for loss in (CountLoss(), RiskLoss(), CompassLoss()):
        out = loss(td)
        assert torch.isfinite(out[loss.loss_key]) and all(torch.isfinite(v) for v in out.values())
    assert all(torch.isfinite(v) for v in PositionLoss()(td).values())


def test_losses_with_humans_have_nonzero_gradients():
    td = _spm_batch(present=True)
    for loss, key in (
        (CountLoss(), keys.AUX_COUNT_LOGITS),
        (PositionLoss(), keys.AUX_HUMAN_POS),
        (TrajectoryLoss(), keys.AUX_HUMAN_FUTURE),
        (RiskLoss(), keys.AUX_RISK),
        (CompassLoss(), keys.AUX_COMPASS),
    ):
        loss(td)[loss.loss_key].backward()
        assert td[key].grad.abs().sum() > 0, type(loss).__name__


def test_collector_mask_leaves_padded_steps_out():
    td = _spm_batch(present=True)
    base = {type(l).__name__: l(td)[l.loss_key].item() for l in (CountLoss(), PositionLoss(), TrajectoryLoss(), RiskLoss())}
    padded = td.clone()
    padded = TensorDict.cat([padded, padded[:, -1:].apply(lambda x: x * 0 + 1e3 if x.is_floating_point() else x)], dim=1)
    valid = torch.ones(2, 5, 1, dtype=torch.bool)
    valid[:, -1] = False
    padded["collector", "mask"] = valid
    for loss in (CountLoss(), PositionLoss(), TrajectoryLoss(), RiskLoss()):
        assert loss(padded)[loss.loss_key].item() == pytest.approx(base[type(loss).__name__], rel=1e-5)


def test_risk_target_by_hand():
    pos = torch.tensor([[[0.5, 0.0], [0.0, 1.0], [0.1, 0.1]], [[3.0, 0.0], [0.0, 0.0], [0.0, 0.0]], [[0.0, 0.0]] * 3])
    mask = torch.tensor([[True, True, False], [True, False, False], [False, False, False]])
    # row 0: closest present at 0.5 m -> 1 - 0.25; row 1: 3 m > d_thr -> 0; row 2: no humans -> 0
    assert risk_target(pos, mask, 2.0).squeeze(-1).tolist() == pytest.approx([0.75, 0.0, 0.0])
    assert risk_target(pos, mask, 4.0).squeeze(-1).tolist() == pytest.approx([0.875, 0.25, 0.0])


def test_compass_target_sectors_by_hand():
    c, s = math.cos(math.radians(-60)), math.sin(math.radians(-60))
    # 4 sectors of 90°: 0 ahead [-45°, 45°), 1 left, 2 behind, 3 right [-135°, -45°)
    pos = torch.tensor([[[1.0, 0.0], [0.2, 0.1], [0.0, 1.5], [-1.0, 0.0], [c, s], [0.0, -0.4]]])
    mask = torch.tensor([[True, True, True, True, True, False]])
    target = compass_target(pos, mask, num_sectors=4, risk_distance=2.0)[0]
    # sector 0: max(1 - 1/2, 1 - 0.2236/2); 1: 1 - 1.5/2; 2: 1 - 1/2; 3: the human at -60°, 1 m: 1 - 1/2
    # (the absent human at 0.4 m on the right is ignored)
    expected = [1 - math.hypot(0.2, 0.1) / 2, 0.25, 0.5, 0.5]
    assert target.tolist() == pytest.approx(expected, abs=1e-6)
    assert compass_target(pos, torch.zeros_like(mask), 4).abs().sum() == 0


def test_risk_and_compass_losses_mse_and_bce():
    pos = torch.tensor([[[1.0, 0.0]], [[0.0, 0.0]]])
    mask = torch.tensor([[True], [False]])
    pred = torch.tensor([[0.0], [0.5]], requires_grad=True)
    td = TensorDict({keys.AUX_RISK: pred, keys.HUMAN_POS: pos, keys.HUMAN_MASK: mask}, [2])
    # targets 0.5 and 0
    assert RiskLoss("mse")(td)["loss_aux_risk"].item() == pytest.approx((0.25 + 0.25) / 2)
    bce = RiskLoss("bce")(td)
    p = torch.sigmoid(pred.detach()).squeeze(-1)
    t = torch.tensor([0.5, 0.0])
    expected = -(t * p.log() + (1 - t) * (1 - p).log()).mean()
    assert bce["loss_aux_risk"].item() == pytest.approx(expected.item(), rel=1e-6)
    assert bce["aux_risk_error"].item() == pytest.approx(((p - t).abs()).mean().item(), rel=1e-6)
    comp = TensorDict({keys.AUX_COMPASS: torch.full((2, 4), 0.5), keys.HUMAN_POS: pos, keys.HUMAN_MASK: mask}, [2])
    # targets [[0.5, 0, 0, 0], [0, 0, 0, 0]]: 7 of 8 entries off by 0.5
    assert CompassLoss(num_sectors=4)(comp)["loss_aux_compass"].item() == pytest.approx(7 * 0.25 / 8)
    with pytest.raises(FalconInputError, match="num_sectors"):
        CompassLoss(num_sectors=8)(comp)


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: RiskLoss(loss_type="huber"), "aux.risk.loss_type"),
        (lambda: RiskLoss(risk_distance=0.0), "aux.risk.risk_distance"),
        (lambda: CompassLoss(num_sectors=0), "aux.compass.num_sectors"),
        (lambda: CountLoss(name="bad name"), "aux loss name"),
    ],
)
def test_bad_parameters_fail_at_construction(make, field):
    with pytest.raises(FalconInputError, match=field):
        make()


def test_set_keys_and_names():
    loss = PositionLoss(name="pos_oracle")
    loss.set_keys(prediction=("mine", "pos"))
    td = TensorDict(
        {("mine", "pos"): torch.ones(1, M, 2), keys.HUMAN_POS: torch.zeros(1, M, 2), keys.HUMAN_MASK: torch.ones(1, M, dtype=torch.bool)},
        [1],
    )
    out = loss(td)
    assert set(out.keys()) == {"loss_aux_pos_oracle", "aux_pos_oracle_error", "aux_pos_oracle_humans"}
    assert out["loss_aux_pos_oracle"].item() == pytest.approx(2.0)  # 1² + 1² per human
    assert ("mine", "pos") in loss.in_keys
    with pytest.raises(FalconInputError, match="accepted"):
        loss.set_keys(pred="x")

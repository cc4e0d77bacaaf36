"""One registry of auxiliary heads: a head registered here (one entry, no other file) validates, builds and trains."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn

from falcon import keys
from falcon.auxiliary import registry
from falcon.auxiliary.registry import AuxHeadSpec, HeadSizes, build_aux_heads, build_aux_loss, data_keys, register_aux_head
from falcon.errors import FalconInputError
from falcon.losses.aux_common import AuxLoss, masked_mean
from falcon.runfiles import read_metrics
from falcon.trainer.config import validate_config
from falcon.trainer.ppo_loop import PPOTrainer
from fake_socialnav_env import make_fake_env
from trainer_helpers import tiny_config

TOY_OUT = (keys.AUX, "goal_distance")


class GoalDistanceLoss(AuxLoss):
    """A toy head's loss: regress the geodesic distance to the goal (metres) from the latent."""

    default_name = "toy"

    @dataclasses.dataclass
    class _AcceptedKeys:
        prediction: NestedKey = TOY_OUT
        target: NestedKey = keys.GEODESIC_TO_GOAL

    def __init__(self, scale: float = 1.0, *, name: str | None = None) -> None:
        self.scale = scale
        super().__init__(name=name)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        pred = tensordict.get(self.tensor_keys.prediction)
        target = tensordict.get(self.tensor_keys.target).to(pred.dtype)
        error = (pred - self.scale * target).pow(2)
        step = self._step_mask(tensordict, pred.shape[:-1])
        loss = masked_mean(error, None if step is None else step.unsqueeze(-1))
        return TensorDict({self.loss_key: loss, self.metric_key("error"): error.mean().sqrt().detach()}, [])


def _toy_head(sizes: HeadSizes) -> TensorDictModule:
    return TensorDictModule(nn.Linear(sizes.latent_size, 1), in_keys=[keys.LATENT], out_keys=[TOY_OUT])


@pytest.fixture
def toy():
    """Registers the toy head for one test, then removes it again."""
    spec = register_aux_head(AuxHeadSpec("toy", _toy_head, GoalDistanceLoss, sized_options=lambda s: {"scale": 0.5}))
    yield spec
    registry.AUX_HEADS.pop("toy")


def test_a_registered_head_validates_builds_and_trains_one_update(toy, tmp_path):
    cfg = tiny_config("toy_head", heads=("toy", "count"), updates=1)
    validate_config(cfg)
    trainer = PPOTrainer(cfg, tmp_path, env_factory=make_fake_env)
    head = trainer.aux_heads["toy"]
    before = [p.detach().clone() for p in head.parameters()]
    assert trainer.parts.loss.aux_losses["toy"].scale == 0.5  # the registry's size-fixed option reached the loss
    trainer.train()
    rows = read_metrics(tmp_path / "metrics.jsonl")
    assert {"train/loss_aux_toy", "train/aux_toy_error", "train/loss_aux_count"} <= set(rows[-1])
    assert any(not torch.equal(a, b) for a, b in zip(before, head.parameters(), strict=True)), "the update left the head"


def test_the_toy_loss_reaches_the_latent_and_takes_its_options(toy):
    heads = build_aux_heads(["toy"], latent_size=16)
    loss = build_aux_loss("toy", HeadSizes(16, 6, 5, 16, 4), {"scale": 2.0})
    assert loss.scale == 2.0  # aux.loss_kwargs win over the size-fixed options
    latent = torch.randn(3, 7, 16, requires_grad=True)
    td = TensorDict({keys.LATENT: latent, keys.GEODESIC_TO_GOAL: torch.rand(3, 7, 1) * 5}, [3, 7])
    loss(heads["toy"](td))[loss.loss_key].backward()
    assert latent.grad is not None and latent.grad.abs().sum() > 0  # so the shared trunk learns from it


def test_the_keys_a_head_reads_come_from_its_modules(toy):
    heads = build_aux_heads(["toy", "trajectory"], latent_size=16, hidden_size=8, num_heads=2)
    sizes = HeadSizes(16, 6, 5, 8, 2)
    assert data_keys(heads["toy"], build_aux_loss("toy", sizes)) == [keys.GEODESIC_TO_GOAL]
    assert data_keys(heads["trajectory"], build_aux_loss("trajectory", sizes)) == [
        keys.HUMAN_COUNT, keys.HUMAN_POS, keys.HUMAN_FUTURE, keys.HUMAN_MASK]


def test_a_head_whose_inputs_the_env_lacks_fails_at_build(toy):
    from falcon.trainer.build import build_aux

    class NoGoalDistance(GoalDistanceLoss):
        @dataclasses.dataclass
        class _AcceptedKeys:
            prediction: NestedKey = TOY_OUT
            target: NestedKey = (keys.PRIVILEGED, "crystal_ball")

    register_aux_head(dataclasses.replace(toy, make_loss=NoGoalDistance), replace=True)
    cfg = tiny_config(heads=("toy",))
    env = make_fake_env(cfg.env, None, 0)
    with pytest.raises(FalconInputError, match="crystal_ball.*'toy'"):
        build_aux(cfg, env, 16)


def test_registry_errors_name_the_field(toy):
    with pytest.raises(FalconInputError, match="registered already"):
        register_aux_head(toy)
    with pytest.raises(FalconInputError, match="identifier"):
        register_aux_head(dataclasses.replace(toy, name="two words"))
    with pytest.raises(FalconInputError, match="aux.loss_kwargs.toy"):
        build_aux_loss("toy", HeadSizes(16, 6, 5, 16, 4), {"colour": "red"})
    cfg = tiny_config(heads=("toy", "crystal_ball"))
    with pytest.raises(FalconInputError, match="aux.heads.*'toy'"):
        validate_config(cfg)

"""Every speed path has a config key (default on) that the trainer applies; off, the same function is computed."""

from __future__ import annotations

import torch
from fake_socialnav_env import make_fake_env
from trainer_helpers import tiny_config

from falcon.modules.recurrent_core import RecurrentTrunk
from falcon.modules.resnet import ChannelsLastMaxPool2d
from falcon.modules.sequence_head import EpisodeSequenceHead, set_length_grouping
from falcon.modules.small_map_conv import SmallMapConv2d
from falcon.modules.visual_encoder import ResNetDepthEncoder, SimpleCNNDepthEncoder
from falcon.trainer.build import build_training
from falcon.trainer.config import ModelConfig


def _lstm_lengths(head: EpisodeSequenceHead, x, is_init) -> tuple[torch.Tensor, list[int]]:
    seen = []
    hook = head.lstm.register_forward_hook(lambda mod, inp, out: seen.append(inp[0].shape[1]))
    try:
        return head(x, is_init), seen
    finally:
        hook.remove()


def test_length_grouping_off_pads_every_segment_to_the_longest_and_computes_the_same():
    torch.manual_seed(0)
    head = EpisodeSequenceHead(6, 3, hidden_size=8, num_heads=2)
    head.packed_episodes = False  # the padded-segment path, where length grouping applies
    x = torch.randn(3, 20, 6, requires_grad=True)
    is_init = torch.zeros(3, 20, dtype=torch.bool)
    is_init[0, [3, 5, 6, 7, 12]] = True  # segments of 3, 2, 1, 1, 5, 8 steps beside two whole rows of 20
    on, on_lengths = _lstm_lengths(head, x, is_init)
    assert set_length_grouping(head, False) == 1
    off, off_lengths = _lstm_lengths(head, x, is_init)
    assert on_lengths == [1, 2, 3, 8, 20]  # groups of lengths 1 | 2 | 3 | 5-8 | 20, each padded to its longest
    assert off_lengths == [20]
    torch.testing.assert_close(on, off, atol=1e-5, rtol=1e-5)
    g = torch.randn_like(on)
    (grad_on,) = torch.autograd.grad((on * g).sum(), x)
    (grad_off,) = torch.autograd.grad((off * g).sum(), x)
    torch.testing.assert_close(grad_on, grad_off, atol=1e-5, rtol=1e-5)


def _parts(**changes):
    cfg = tiny_config("speed", heads=("count", "trajectory"))
    cfg.model.variant, cfg.model.overrides = "falcon_mini", {"hidden_size": 16}  # a ResNet: it has both encoder paths
    for dotted, value in changes.items():
        group, key = dotted.split("__")
        setattr(getattr(cfg, group), key, value)
    return build_training(cfg, make_fake_env)


def _flags(parts):
    modules = list(parts.net.network.modules()) + list(parts.aux_heads.modules())
    return ({m.dense for m in modules if isinstance(m, SmallMapConv2d)},
            {m.channels_last for m in modules if isinstance(m, ChannelsLastMaxPool2d)},
            {m.group_by_length for m in modules if isinstance(m, EpisodeSequenceHead)},
            {m.segment_lstm for m in modules if isinstance(m, RecurrentTrunk)},
            bool(parts.optimizer.defaults["fused"]))


def test_the_trainer_turns_each_path_on_by_default_and_off_by_its_key():
    assert _flags(_parts()) == ({True}, {True}, {True}, {True}, True)
    off = _parts(model__small_map_convs=False, model__channels_last_pool=False, aux__group_by_length=False,
                 model__segment_lstm=False, trainer__fused_adam=False)
    assert _flags(off) == ({False}, {False}, {False}, {False}, False)


def _depth_encoder(parts):
    (enc,) = [m for m in parts.net.network.modules() if isinstance(m, ResNetDepthEncoder)]
    return enc


def test_the_trainer_caps_the_encoders_calls_by_default_and_not_with_a_null_budget():
    enc = _depth_encoder(_parts())
    budget = ModelConfig().encoder_chunk_mib
    assert enc.max_batch == max(1, int(budget * 2**20 // (enc.values_per_sample() * 4)))
    assert _depth_encoder(_parts(model__encoder_chunk_mib=None)).max_batch is None
    assert _depth_encoder(_parts(model__encoder_chunk_mib=0.01)).max_batch < enc.max_batch


def test_the_trainer_runs_the_small_cnn_channels_last_by_default_and_not_with_its_key_off():
    def flag(**changes):
        cfg = tiny_config("speed")
        for key, value in changes.items():
            setattr(cfg.model, key, value)
        (enc,) = [m for m in build_training(cfg, make_fake_env).net.network.modules()
                  if isinstance(m, SimpleCNNDepthEncoder)]
        return enc.channels_last

    assert flag() is True
    assert flag(channels_last_cnn=False) is False

"""The encoder's speed paths compute the same function: dense small-map convs, channels-last max-pool, the small CNN
in channels-last memory, bf16 autocast, a large batch in pieces.

Each is switched off by its config key through ``set_encoder_speed_paths`` / ``set_encoder_precision`` /
``set_encoder_chunking``.
"""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from falcon.errors import FalconInputError
from falcon.modules.resnet import ChannelsLastMaxPool2d
from falcon.modules.small_map_conv import MIN_FP32_BATCH, SmallMapConv2d, dense_tap_index, use_small_map_convs
from falcon.modules.visual_encoder import (
    ResNetDepthEncoder,
    SimpleCNNDepthEncoder,
    set_encoder_chunking,
    set_encoder_precision,
    set_encoder_speed_paths,
)

CASES = [  # (in, out, kernel, stride, padding, input side, bias)
    (8, 4, 3, 1, 1, 2, False),
    (6, 5, 3, 2, 1, 4, True),
    (4, 7, 3, 2, 1, 3, False),
    (5, 3, 1, 2, 0, 4, False),
    (3, 2, 3, 1, 0, 3, True),
]


@pytest.mark.parametrize("cin,cout,k,s,p,side,bias", CASES)
def test_dense_path_matches_conv2d_values_and_gradients(cin, cout, k, s, p, side, bias):
    torch.manual_seed(0)
    conv = SmallMapConv2d(cin, cout, k, stride=s, padding=p, bias=bias, input_hw=(side, side))
    x = torch.randn(MIN_FP32_BATCH, cin, side, side, requires_grad=True)
    x_ref = x.detach().clone().requires_grad_()
    y = conv(x)
    y_ref = F.conv2d(x_ref, conv.weight, conv.bias, stride=s, padding=p)
    assert y.shape == y_ref.shape
    assert torch.allclose(y, y_ref, atol=1e-5)
    g = torch.randn_like(y)
    (wg,) = torch.autograd.grad((y * g).sum(), [conv.weight], retain_graph=True)
    (wg_ref,) = torch.autograd.grad((y_ref * g).sum(), [conv.weight], retain_graph=True)
    assert torch.allclose(wg, wg_ref, atol=1e-4)
    (xg,) = torch.autograd.grad((y * g).sum(), [x])
    (xg_ref,) = torch.autograd.grad((y_ref * g).sum(), [x_ref])
    assert torch.allclose(xg, xg_ref, atol=1e-5)


def test_tap_index_counts_every_kernel_tap_inside_the_map():
    index, (oh, ow) = dense_tap_index((2, 2), (3, 3), (1, 1), (1, 1))
    assert (oh, ow) == (2, 2)
    # with a 3x3 kernel every output cell of a 2x2 map sees all four input cells, each through a different tap
    assert (index < 9).all()
    assert all(len(set(row.tolist())) == 4 for row in index)
    index, _ = dense_tap_index((4, 4), (3, 3), (2, 2), (1, 1))
    assert ((index < 9).sum(dim=1) == torch.tensor([4, 6, 6, 9])).all()  # corner cells lose the padded taps


def test_other_input_sizes_and_small_fp32_batches_fall_back_to_conv2d():
    torch.manual_seed(1)
    conv = SmallMapConv2d(4, 4, 3, padding=1, bias=False, input_hw=(2, 2))
    for x in (torch.randn(2, 4, 5, 5), torch.randn(3, 4, 2, 2)):
        assert torch.allclose(conv(x), F.conv2d(x, conv.weight, padding=1), atol=1e-6)


def test_cached_dense_weight_follows_optimizer_steps_and_data_copies():
    torch.manual_seed(2)
    conv = SmallMapConv2d(8, 8, 3, padding=1, bias=False, input_hw=(2, 2))
    x = torch.randn(MIN_FP32_BATCH, 8, 2, 2)
    opt = torch.optim.Adam(conv.parameters(), lr=0.1)
    for step in range(3):
        with torch.no_grad():
            assert torch.allclose(conv(x), F.conv2d(x, conv.weight, padding=1), atol=1e-5), step
        conv(x).square().mean().backward()
        opt.step()
        opt.zero_grad()
    with torch.no_grad():
        conv(x)
        conv.weight.data.copy_(torch.randn_like(conv.weight))  # torchrl's weight sync: no version bump
        assert torch.allclose(conv(x), F.conv2d(x, conv.weight, padding=1), atol=1e-5)
        conv.load_state_dict({"weight": torch.randn_like(conv.weight)})
        assert torch.allclose(conv(x), F.conv2d(x, conv.weight, padding=1), atol=1e-5)


def test_swap_keeps_parameters_state_dict_and_function():
    torch.manual_seed(3)
    plain = ResNetDepthEncoder(1, 64, 64, 32, resnet_depth=18, base_planes=16, groups=8)
    fast = ResNetDepthEncoder(1, 64, 64, 32, resnet_depth=18, base_planes=16, groups=8)
    assert set_encoder_speed_paths(plain, small_map_convs=False, channels_last_pool=False) == 6  # 5 convs, 1 pool
    assert list(plain.state_dict()) == list(fast.state_dict())
    fast.load_state_dict(plain.state_dict())
    swapped = [n for n, m in fast.named_modules() if isinstance(m, SmallMapConv2d)]
    # 64² → 2×2 maps in the last stage: its 4 3x3 convs and the compression conv (not the 1x1 shortcut)
    assert len(swapped) == 5 and all(n.startswith(("backbone.layer4", "compression")) for n in swapped)
    assert not any("downsample" in n for n in swapped)
    assert sum(1 for _ in fast.parameters()) == sum(1 for _ in plain.parameters())
    depth = torch.rand(MIN_FP32_BATCH, 1, 64, 64)
    assert torch.allclose(fast(depth), plain(depth), atol=1e-4)
    fast(depth).sum().backward()
    plain(depth).sum().backward()
    for (name, a), b in zip(fast.named_parameters(), plain.parameters()):
        assert torch.allclose(a.grad, b.grad, atol=1e-3, rtol=1e-3), name


def test_switched_off_the_paths_take_pytorchs_own_kernels():
    torch.manual_seed(8)
    enc = ResNetDepthEncoder(1, 64, 64, 32, resnet_depth=18, base_planes=16, groups=8)
    conv = enc.compression[0]
    depth = torch.rand(MIN_FP32_BATCH, 1, 64, 64)
    with torch.no_grad():
        ref = enc(depth)
    assert isinstance(conv, SmallMapConv2d) and conv._cache is not None  # the dense matrix was built and cached
    pooled = enc.backbone.maxpool(torch.rand(2, 16, 8, 8, requires_grad=True))
    assert type(pooled.grad_fn).__name__ == "_ChannelsLastMaxPoolFunctionBackward"
    set_encoder_speed_paths(enc, small_map_convs=False, channels_last_pool=False)
    conv._cache = None
    with torch.no_grad():
        off = enc(depth)
    assert conv._cache is None and torch.allclose(off, ref, atol=1e-4)
    pooled = enc.backbone.maxpool(torch.rand(2, 16, 8, 8, requires_grad=True))
    assert type(pooled.grad_fn).__name__ == "MaxPool2DWithIndicesBackward0"
    set_encoder_speed_paths(enc)  # the defaults: both on again
    with torch.no_grad():
        enc(depth)
    assert conv._cache is not None


def test_no_swap_where_maps_stay_large():
    net = nn.Sequential(nn.Conv2d(1, 4, 3, padding=1), nn.Conv2d(4, 4, 3, stride=2, padding=1))
    assert use_small_map_convs(net, torch.zeros(1, 1, 8, 8)) == 0
    assert use_small_map_convs(net, torch.zeros(1, 1, 4, 4)) == 1  # the second conv's output is 2×2


def test_channels_last_max_pool_matches_max_pool():
    torch.manual_seed(4)
    x = torch.randn(3, 5, 9, 8, requires_grad=True)
    x_ref = x.detach().clone().requires_grad_()
    y = ChannelsLastMaxPool2d(3, 2, 1)(x)
    y_ref = nn.MaxPool2d(3, 2, 1)(x_ref)
    assert torch.equal(y, y_ref) and y.is_contiguous()
    g = torch.randn_like(y)
    (y * g).sum().backward()
    (y_ref * g).sum().backward()
    assert torch.equal(x.grad, x_ref.grad)


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_channels_last_max_pool_ties_pick_the_same_input(dtype):
    # after a ReLU many window values tie at 0: both layouts must send the gradient to the same element
    torch.manual_seed(6)
    x = torch.randint(-2, 3, (4, 6, 12, 10)).to(dtype).relu().requires_grad_()
    x_ref = x.detach().clone().requires_grad_()
    y, y_ref = ChannelsLastMaxPool2d(3, 2, 1)(x), nn.MaxPool2d(3, 2, 1)(x_ref)
    g = torch.randn_like(y)
    (y * g).sum().backward()
    (y_ref * g).sum().backward()
    assert torch.equal(y, y_ref) and torch.equal(x.grad, x_ref.grad)


def test_stem_relu_after_pool_is_the_release_order():
    # the release's stem is conv -> GN -> ReLU -> max-pool; ours pools first (cheaper), same values and gradients
    from falcon.modules.resnet import resnet18

    torch.manual_seed(7)
    net = resnet18(1, base_planes=16, groups=8)
    assert [k for k in net.state_dict() if k.startswith("stem")] == ["stem.0.weight", "stem.1.weight", "stem.1.bias"]
    x = torch.rand(3, 1, 32, 32)
    out = net.stem_relu(net.maxpool(net.stem(x)))
    ref = F.max_pool2d(F.relu(net.stem(x)), 3, 2, 1)
    assert torch.equal(out, ref)
    grads = [torch.autograd.grad((y * torch.linspace(-1, 1, y.numel()).view_as(y)).sum(), net.stem[0].weight)[0]
             for y in (net.stem_relu(net.maxpool(net.stem(x))), F.max_pool2d(F.relu(net.stem(x)), 3, 2, 1))]
    assert torch.allclose(grads[0], grads[1], atol=1e-6)


def test_bf16_precision_stays_close_to_fp32_and_returns_fp32():
    torch.manual_seed(5)
    enc = ResNetDepthEncoder(1, 64, 64, 32, resnet_depth=18, base_planes=16, groups=8)
    depth = torch.rand(4, 1, 64, 64)
    with torch.no_grad():
        ref = enc(depth)
        assert set_encoder_precision(enc, "bf16") == 1
        out = enc(depth)
    assert out.dtype == torch.float32 and all(p.dtype == torch.float32 for p in enc.parameters())
    assert not torch.equal(out, ref)  # it did run in bf16
    assert (out - ref).abs().max() <= 0.05 * ref.abs().max()
    with pytest.raises(FalconInputError, match="accepted"):
        set_encoder_precision(enc, "fp16")


def test_config_rejects_unknown_precision():
    from falcon.trainer.config import TrainConfig, validate_config

    cfg = TrainConfig(name="x")
    cfg.model.precision = "half"
    with pytest.raises(FalconInputError, match="model.precision"):
        validate_config(cfg)


@pytest.mark.parametrize("bad", [0, -5.0, "big", True])
def test_config_rejects_an_impossible_chunk_budget(bad):
    from falcon.trainer.config import TrainConfig, validate_config

    cfg = TrainConfig(name="x")
    cfg.model.encoder_chunk_mib = bad
    with pytest.raises(FalconInputError, match="model.encoder_chunk_mib"):
        validate_config(cfg)


def test_grouped_conv_keeps_the_conv2d_path():
    torch.manual_seed(6)
    conv = SmallMapConv2d(4, 4, 3, padding=1, groups=2, bias=False, input_hw=(2, 2))
    assert not conv.dense_ok
    x = torch.randn(MIN_FP32_BATCH, 4, 2, 2)
    assert torch.allclose(conv(x), F.conv2d(x, conv.weight, padding=1, groups=2), atol=1e-6)


def test_module_examples_run():
    import doctest

    import falcon.modules.small_map_conv as small_map_conv

    result = doctest.testmod(small_map_conv)
    assert result.attempted > 0 and result.failed == 0


def _net_calls(enc) -> list[int]:
    """Batch sizes of the encoder's network calls during the next forward (a hook on its first conv)."""
    first = next(m for m in enc.modules() if isinstance(m, nn.Conv2d))
    seen: list[int] = []
    first.register_forward_hook(lambda mod, inp, out: seen.append(inp[0].shape[0]))
    return seen


@pytest.mark.parametrize("make", [lambda: ResNetDepthEncoder(1, 32, 32, 16, resnet_depth=18, base_planes=8, groups=4),
                                  lambda: SimpleCNNDepthEncoder(1, 40, 40, 16)])
def test_pieces_compute_the_one_call_values_and_gradients(make):
    torch.manual_seed(3)
    enc = make()
    depth = torch.rand(2, 11, 1, *enc.input_hw)  # (B, T, ...) as a minibatch of sequences: 22 samples
    per_sample_mib = enc.values_per_sample() * 4 / 2**20
    assert set_encoder_chunking(enc, 5.5 * per_sample_mib) == [5]  # 5 fp32 samples fit
    calls = _net_calls(enc)
    out = enc(depth)
    assert calls == [5, 5, 5, 5, 2]
    g = torch.randn_like(out)
    grads = torch.autograd.grad((out * g).sum(), list(enc.parameters()))
    assert set_encoder_chunking(enc, None) == [None]
    calls.clear()
    ref = enc(depth)
    assert calls == [22]
    ref_grads = torch.autograd.grad((ref * g).sum(), list(enc.parameters()))
    torch.testing.assert_close(out, ref, atol=1e-5, rtol=1e-5)
    for a, b in zip(grads, ref_grads):
        torch.testing.assert_close(a, b, atol=1e-4, rtol=1e-4)


def test_the_cap_counts_the_precisions_bytes_and_refuses_a_non_positive_budget():
    enc = ResNetDepthEncoder(1, 32, 32, 16, resnet_depth=18, base_planes=8, groups=4)
    mib = 10 * enc.values_per_sample() * 4 / 2**20
    assert set_encoder_chunking(enc, mib) == [10]
    set_encoder_precision(enc, "bf16")
    assert set_encoder_chunking(enc, mib) == [20]  # 2 bytes a value
    assert set_encoder_chunking(enc, 1e-9) == [1]  # at least one sample a call
    for bad in (0, -1.0):
        with pytest.raises(FalconInputError, match="model.encoder_chunk_mib"):
            set_encoder_chunking(enc, bad)


@pytest.mark.parametrize("side", [64, 16])  # CNN_LAYERS, and CNN_LAYERS_SMALL under 36 pixels
def test_the_channels_last_cnn_computes_the_nchw_values_and_gradients(side):
    torch.manual_seed(0)
    enc = SimpleCNNDepthEncoder(1, side, side, hidden_size=16)
    depth = torch.rand(3, 5, 1, side, side)  # (B, T, C, h, w)
    strides = []
    hook = enc.convs[0].register_forward_hook(lambda m, inp, out: strides.append((inp[0].stride(1), out.stride(1))))
    try:
        y = enc(depth)
        grads = torch.autograd.grad(y.square().sum(), list(enc.parameters()))
        assert set_encoder_speed_paths(enc, channels_last_cnn=False) == 1
        y_ref = enc(depth)
        grads_ref = torch.autograd.grad(y_ref.square().sum(), list(enc.parameters()))
    finally:
        hook.remove()
    (_, oh, ow) = enc.convs[0](torch.zeros(1, 1, side, side)).shape[1:]
    assert strides == [(1, 1), (side * side, oh * ow)]  # on: channels-last in and out; off: NCHW
    torch.testing.assert_close(y, y_ref, atol=1e-6, rtol=1e-5)
    for a, b in zip(grads, grads_ref, strict=True):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4)


"""GroupNorm ResNet family and depth encoders: shapes for 64/128/256 inputs, norms, errors."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from falcon.errors import FalconInputError
from falcon.modules.resnet import BasicBlock, Bottleneck, make_resnet
from falcon.modules.variants import get_variant
from falcon.modules.visual_encoder import ResNetDepthEncoder, SimpleCNNDepthEncoder, make_depth_encoder
from policy_specs import single_thread  # noqa: F401 (autouse fixture)


def _ceil_halvings(side: int, n: int = 5) -> int:
    for _ in range(n):
        side = math.ceil(side / 2)
    return side


@pytest.mark.parametrize("size", [64, 128, 256])
@pytest.mark.parametrize("depth,final", [(18, 8 * 32), (50, 8 * 32 * 4)])
def test_resnet_output_shape(size, depth, final):
    net = make_resnet(depth, in_channels=1, base_planes=32, groups=16).eval()
    with torch.no_grad():
        out = net(torch.rand(2, 1, size, size))
    assert out.shape == (2, final, size // 32, size // 32)
    assert net.final_channels == final
    assert net.output_spatial(size) == size // 32


def test_resnet_odd_and_non_square_inputs():
    net = make_resnet(18, in_channels=1, base_planes=16, groups=8).eval()
    with torch.no_grad():
        out = net(torch.rand(1, 1, 100, 70))
    assert out.shape[-2:] == (_ceil_halvings(100), _ceil_halvings(70))
    assert (net.output_spatial(100), net.output_spatial(70)) == out.shape[-2:]


def test_resnet_blocks_and_norms():
    net18, net50 = make_resnet(18, 1), make_resnet(50, 1)
    assert [len(getattr(net18, f"layer{i}")) for i in range(1, 5)] == [2, 2, 2, 2]
    assert [len(getattr(net50, f"layer{i}")) for i in range(1, 5)] == [3, 4, 6, 3]
    assert all(isinstance(b, BasicBlock) for b in net18.layer3)
    assert all(isinstance(b, Bottleneck) for b in net50.layer3)
    for net in (net18, net50):
        mods = list(net.modules())
        assert not any(isinstance(m, nn.modules.batchnorm._BatchNorm) for m in mods)
        assert all(m.num_groups == 16 for m in mods if isinstance(m, nn.GroupNorm))
        assert all(m.bias is None for m in mods if isinstance(m, nn.Conv2d))
    # the bottleneck's stride sits on its 3x3 conv (habitat-baselines / ResNet v1.5)
    first = net50.layer2[0].convs
    assert first[0].stride == (1, 1) and first[3].stride == (2, 2)


def test_resnet_rejects_bad_config():
    with pytest.raises(FalconInputError, match="groups"):
        make_resnet(18, 1, base_planes=32, groups=5)
    with pytest.raises(FalconInputError, match="accepted"):
        make_resnet(101, 1)


@pytest.mark.parametrize("size,pool,spatial,channels", [(64, False, 2, 512), (128, False, 4, 128), (256, True, 4, 128), (256, False, 8, 32)])
def test_resnet_encoder_compresses_to_about_2048(size, pool, spatial, channels):
    enc = ResNetDepthEncoder(1, size, size, hidden_size=32, resnet_depth=18, avg_pool=pool).eval()
    assert enc.feature_shape == (channels, spatial, spatial)
    assert channels * spatial * spatial == 2048
    with torch.no_grad():
        out = enc(torch.rand(2, 3, 1, size, size))  # (B, T, C, h, w) sequences fold and unfold
    assert out.shape == (2, 3, 32)
    assert (out >= 0).all()  # Linear + ReLU


def test_release_geometry_resnet50():
    """The release: 256² pooled to 128², ResNet-50 -> 1024x4x4, compression to 128x4x4, Linear(2048 -> 512)."""
    enc = make_depth_encoder(get_variant("falcon", avg_pool=True), (1, 256, 256))
    assert enc.backbone.final_channels == 1024
    assert enc.feature_shape == (128, 4, 4)
    assert enc.fc[1].in_features == 2048 and enc.fc[1].out_features == 512


@pytest.mark.parametrize("size", [8, 16, 64, 128])
def test_small_cnn_shapes(size):
    enc = SimpleCNNDepthEncoder(1, size, size, hidden_size=64)
    out = enc(torch.rand(5, 1, size, size))
    assert out.shape == (5, 64)
    if size >= 36:  # habitat-baselines' SimpleCNN geometry: 8x8/4, 4x4/2, 3x3/1
        s = ((size - 8) // 4 + 1 - 4) // 2 + 1 - 2
        assert enc.feature_shape == (32, s, s)

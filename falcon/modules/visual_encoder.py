"""Depth encoders: a GroupNorm ResNet with the release's compression, or a small CNN.

ResNet path (habitat-baselines' ``ResNetEncoder`` + ``PointNavResNetNet``, SPEC §5)::

    depth (.., 1, h, w) -> [2x average pool] -> ResNet -> 3x3 conv to C channels
        -> GroupNorm(1, C) -> ReLU -> flatten (C·s_h·s_w ≈ compressed_features)
        -> Linear -> hidden -> ReLU

``C = round(compressed_features / (s_h · s_w))`` with ``s`` the ResNet's output
side, so that the flat size stays near 2048 whatever the input size: for the
release's 128² ResNet input, ``s = 4`` and ``C = 128``.

CNN path (habitat-baselines' ``SimpleCNN``): convs 8×8/4 (32), 4×4/2 (64),
3×3/1 (32) with ReLUs, flatten, Linear -> hidden -> ReLU. Fast on CPU. Those
kernels need at least 36 pixels per side; smaller images (e.g. 16² test envs)
get padded 3×3 convs with strides 2, 2, 1 instead (:data:`CNN_LAYERS_SMALL`).

Both accept any number of leading batch dims (``(B, ...)`` steps and
``(B, T, ...)`` sequences).

Speed paths (none changes the function computed; each has its config key and
its on/off rows in BENCHMARKS.md "Speed paths"): the ResNet's convs whose
output map has at most 4 cells run as one dense GEMM
(:mod:`falcon.modules.small_map_conv`, ``model.small_map_convs``; the last
stage at 64² depth), its stem max-pool runs in channels-last memory
(:class:`~falcon.modules.resnet.ChannelsLastMaxPool2d`,
``model.channels_last_pool``), the small CNN's convs run in channels-last
memory on the CPU (``SimpleCNNDepthEncoder.channels_last``,
``model.channels_last_cnn``: oneDNN's NCHW convolution re-lays its input out
in the backward; one channel of depth is ambiguous between the two layouts,
so the input is laid out with ``Tensor.to(memory_format=...)``), all switched by
:func:`set_encoder_speed_paths`;
and :func:`set_encoder_precision` with ``"bf16"`` (``model.precision``) runs
the encoder's convs and matmuls under bfloat16 autocast (fp32 weights and
output; its rows ``model.precision=bf16`` there). :func:`set_encoder_chunking`
(``model.encoder_chunk_mib``) runs a large batch (a training minibatch) in
pieces whose feature maps take at most that many MiB each, the pieces' outputs
concatenated: every sample's features are its own (GroupNorm normalises per
sample), so the function is the same, and its gradients are the sum over the
pieces (its row ``model.encoder_chunk_mib`` there: PyTorch's CPU convolutions
slow down on calls of gigabytes).
"""

from __future__ import annotations

import torch
from torch import nn

from falcon.errors import FalconInputError
from falcon.modules.resnet import ChannelsLastMaxPool2d, make_resnet
from falcon.modules.small_map_conv import SmallMapConv2d, use_small_map_convs
from falcon.modules.variants import PolicyVariant

__all__ = ["ResNetDepthEncoder", "SimpleCNNDepthEncoder", "make_depth_encoder", "set_encoder_precision",
           "set_encoder_speed_paths", "set_encoder_chunking", "PRECISIONS", "CNN_LAYERS", "CNN_LAYERS_SMALL"]

#: compute precisions of the depth encoder: autocast dtype per name (None: plain fp32)
PRECISIONS = {"fp32": None, "bf16": torch.bfloat16}

#: (out_channels, kernel, stride, padding) of the small CNN's conv layers
CNN_LAYERS = ((32, 8, 4, 0), (64, 4, 2, 0), (32, 3, 1, 0))
#: the same widths for images under CNN_MIN_SIDE pixels per side
CNN_LAYERS_SMALL = ((32, 3, 2, 1), (64, 3, 2, 1), (32, 3, 1, 1))
CNN_MIN_SIDE = 36  # pixels; the smallest side CNN_LAYERS accept


class _DepthEncoderBase(nn.Module):
    """Shared input handling: fold leading dims, optional pooling, compute precision."""

    def __init__(self, in_channels: int, height: int, width: int, avg_pool: bool):
        super().__init__()
        if height < 1 or width < 1 or in_channels < 1:
            raise FalconInputError(f"depth shape must be (C, h, w) with positive sides, got {(in_channels, height, width)}", field="depth")
        self.in_channels, self.height, self.width = in_channels, height, width
        self.avg_pool = avg_pool
        self.pool = nn.AvgPool2d(2) if avg_pool else nn.Identity()
        # after the optional 2x pooling (floor, as AvgPool2d does)
        self.input_hw = (height // 2, width // 2) if avg_pool else (height, width)
        if min(self.input_hw) < 1:
            raise FalconInputError(f"depth {height}x{width} is too small to pool 2x", field="avg_pool")
        #: a key of PRECISIONS: the dtype the convs and matmuls run in (set_encoder_precision)
        self.precision = "fp32"
        #: the most samples one call of the network takes; None: any number (set_encoder_chunking)
        self.max_batch: int | None = None
        self._values_per_sample: int | None = None

    def _images(self, depth: torch.Tensor) -> tuple[torch.Tensor, torch.Size]:
        lead = depth.shape[:-3]
        x = depth.reshape(-1, *depth.shape[-3:])
        return self.pool(x), lead

    def _features(self, x: torch.Tensor) -> torch.Tensor:
        if self.max_batch is None or x.shape[0] <= self.max_batch:
            return self._call(x)
        return torch.cat([self._call(part) for part in x.split(self.max_batch)])

    def _call(self, x: torch.Tensor) -> torch.Tensor:
        dtype = PRECISIONS[self.precision]
        if dtype is None:
            return self._net(x)
        with torch.autocast(x.device.type, dtype=dtype):
            return self._net(x).float()

    def values_per_sample(self) -> int:
        """Feature-map values one sample's pass writes (every leaf module's output), found by one probe forward."""
        if self._values_per_sample is None:
            total = [0]
            hooks = [m.register_forward_hook(lambda mod, inp, out: total.__setitem__(0, total[0] + out.numel()))
                     for name, m in self.named_modules() if name != "pool" and not list(m.children())]
            param = next(self.parameters())
            try:
                with torch.no_grad():
                    self._net(torch.zeros(1, self.in_channels, *self.input_hw, device=param.device))
            finally:
                for h in hooks:
                    h.remove()
            self._values_per_sample = total[0]
        return self._values_per_sample


class ResNetDepthEncoder(_DepthEncoderBase):
    """GroupNorm ResNet + compression conv + Linear, see the module docstring."""

    def __init__(
        self,
        in_channels: int,
        height: int,
        width: int,
        hidden_size: int,
        resnet_depth: int = 50,
        base_planes: int = 32,
        groups: int = 16,
        avg_pool: bool = False,
        compressed_features: int = 2048,
    ):
        super().__init__(in_channels, height, width, avg_pool)
        self.backbone = make_resnet(resnet_depth, in_channels, base_planes, groups)
        sh, sw = (self.backbone.output_spatial(s) for s in self.input_hw)
        channels = max(1, int(round(compressed_features / (sh * sw))))
        self.compression = nn.Sequential(
            nn.Conv2d(self.backbone.final_channels, channels, kernel_size=3, padding=1, bias=False),
            nn.GroupNorm(1, channels),
            nn.ReLU(inplace=True),
        )
        self.feature_shape = (channels, sh, sw)
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(channels * sh * sw, hidden_size), nn.ReLU(inplace=True))
        self.out_features = hidden_size
        # (the dense path is switched at run time: set_encoder_speed_paths)
        use_small_map_convs(self, torch.zeros(1, in_channels, height, width))

    def _net(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(self.compression(self.backbone(x)))

    def forward(self, depth: torch.Tensor) -> torch.Tensor:
        x, lead = self._images(depth)
        return self._features(x).reshape(*lead, self.out_features)


class SimpleCNNDepthEncoder(_DepthEncoderBase):
    """Three convs + Linear (habitat-baselines' SimpleCNN), for fast CPU runs."""

    def __init__(self, in_channels: int, height: int, width: int, hidden_size: int, avg_pool: bool = False):
        super().__init__(in_channels, height, width, avg_pool)
        layers: list[nn.Module] = []
        c, (h, w) = in_channels, self.input_hw
        spec = CNN_LAYERS if min(h, w) >= CNN_MIN_SIDE else CNN_LAYERS_SMALL
        for out_c, k, s, p in spec:
            h, w = (h + 2 * p - k) // s + 1, (w + 2 * p - k) // s + 1
            layers += [nn.Conv2d(c, out_c, kernel_size=k, stride=s, padding=p), nn.ReLU(inplace=True)]
            c = out_c
        self.convs = nn.Sequential(*layers)
        self.feature_shape = (c, h, w)
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(c * h * w, hidden_size), nn.ReLU(inplace=True))
        self.out_features = hidden_size
        #: the convs in channels-last memory on the CPU (model.channels_last_cnn; the flatten reads NCHW order)
        self.channels_last = True

    def _net(self, x: torch.Tensor) -> torch.Tensor:
        if self.channels_last and x.device.type == "cpu":
            # .to, not .contiguous(memory_format=...): the latter returns a one-channel NCHW tensor unchanged (its
            # strides already count as channels-last), and the conv then keeps NCHW; .to sets the strides
            x = x.to(memory_format=torch.channels_last)
        return self.fc(self.convs(x))

    def forward(self, depth: torch.Tensor) -> torch.Tensor:
        x, lead = self._images(depth)
        return self._features(x).reshape(*lead, self.out_features)


def make_depth_encoder(variant: PolicyVariant, depth_shape: tuple[int, ...]) -> ResNetDepthEncoder | SimpleCNNDepthEncoder:
    """The depth encoder ``variant`` names, for depth observations shaped ``(C, h, w)``."""
    if len(depth_shape) != 3:
        raise FalconInputError(f"depth spec shape must be (C, h, w), got {tuple(depth_shape)}", field="observation_spec.depth")
    c, h, w = (int(s) for s in depth_shape)
    if variant.encoder == "resnet":
        return ResNetDepthEncoder(
            c, h, w, variant.hidden_size, variant.resnet_depth, variant.base_planes, variant.groups,
            variant.avg_pool, variant.compressed_features,
        )
    return SimpleCNNDepthEncoder(c, h, w, variant.hidden_size, variant.avg_pool)


def set_encoder_precision(module: nn.Module, precision: str) -> int:
    """Sets the compute precision of every depth encoder inside ``module``; returns how many.

    ``precision`` is a key of :data:`PRECISIONS` (``fp32`` or ``bf16``); weights
    stay fp32 and so do the encoder's outputs, so the recurrent core, heads and
    losses are unchanged and checkpoints load either way.
    """
    if precision not in PRECISIONS:
        raise FalconInputError(f"unknown precision {precision!r}; accepted: {list(PRECISIONS)}", field="model.precision")
    encoders = [m for m in module.modules() if isinstance(m, _DepthEncoderBase)]
    for m in encoders:
        m.precision = precision
    return len(encoders)


def set_encoder_chunking(module: nn.Module, chunk_mib: float | None) -> list[int | None]:
    """Caps each depth encoder's call inside ``module`` at ``chunk_mib`` MiB of feature maps.

    The config's ``model.encoder_chunk_mib``.

    An encoder takes at most ``floor(chunk_mib MiB / (values per sample × bytes per value of its precision))``
    samples (at least 1) a call; ``None`` lifts the cap. Set the precision first (bf16 halves the bytes).
    Returns each encoder's cap.
    """
    if chunk_mib is not None and not chunk_mib > 0:
        raise FalconInputError(f"must be > 0 or null, got {chunk_mib!r}", field="model.encoder_chunk_mib")
    caps = []
    for m in module.modules():
        if isinstance(m, _DepthEncoderBase):
            if chunk_mib is None:
                m.max_batch = None
            else:
                value_bytes = (PRECISIONS[m.precision] or torch.float32).itemsize
                m.max_batch = max(1, int(chunk_mib * 2**20 // (m.values_per_sample() * value_bytes)))
            caps.append(m.max_batch)
    return caps


def set_encoder_speed_paths(module: nn.Module, *, small_map_convs: bool = True, channels_last_pool: bool = True,
                            channels_last_cnn: bool = True) -> int:
    """Switches the encoders' speed paths inside ``module``.

    The keys are ``model.small_map_convs``, ``model.channels_last_pool`` and
    ``model.channels_last_cnn``. Off, each path's module computes like its
    plain PyTorch layers (``nn.Conv2d``, ``nn.MaxPool2d``, the small CNN in
    NCHW); on (the default) it takes its faster route to the same values.
    Returns how many modules were set.
    """
    convs = [m for m in module.modules() if isinstance(m, SmallMapConv2d)]
    pools = [m for m in module.modules() if isinstance(m, ChannelsLastMaxPool2d)]
    cnns = [m for m in module.modules() if isinstance(m, SimpleCNNDepthEncoder)]
    for m in convs:
        m.dense = bool(small_map_convs)
    for m in pools:
        m.channels_last = bool(channels_last_pool)
    for m in cnns:
        m.channels_last = bool(channels_last_cnn)
    return len(convs) + len(pools) + len(cnns)

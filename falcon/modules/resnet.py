"""GroupNorm ResNets for depth input, shaped like habitat-baselines' ``resnet.py``.

The Falcon release (SPEC §5) encodes depth with habitat-baselines' ResNet-50
built on GroupNorm (batch statistics are meaningless in on-policy RL, where a
minibatch is a few correlated rollouts), with 32 base planes and 16 groups.
torchvision cannot be installed beside this torch build, so the family lives
here:

- a 7×7 stride-2 stem conv + GroupNorm, a 3×3 stride-2 max-pool, ReLU (the
  release's ReLU-then-pool, reordered: the same function, see ``ResNet``);
- four stages of :class:`BasicBlock` (ResNet-18/34) or :class:`Bottleneck`
  (ResNet-50) blocks with ``base_planes × (1, 2, 4, 8)`` planes, strides
  ``(1, 2, 2, 2)``; the stride of a bottleneck sits on its 3×3 conv, and a
  1×1 conv + GroupNorm projects the shortcut where shape changes;
- every conv is bias-free (GroupNorm carries the affine terms).

The total spatial reduction is 32: an ``s × s`` input leaves ``ceil^5(s)``
cells per side (each stride-2 layer maps ``s`` to ``ceil(s / 2)``).

>>> import torch
>>> net = resnet18(in_channels=1, base_planes=32, groups=16)
>>> net(torch.zeros(2, 1, 64, 64)).shape
torch.Size([2, 256, 2, 2])
>>> net.output_spatial(64), net.final_channels
(2, 256)
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.modules.utils import _pair

from falcon.errors import FalconInputError

__all__ = ["ChannelsLastMaxPool2d", "BasicBlock", "Bottleneck", "ResNet", "resnet18", "resnet34", "resnet50", "RESNET_LAYERS", "make_resnet"]


def conv3x3(in_planes: int, out_planes: int, stride: int = 1) -> nn.Conv2d:
    """3×3 convolution with padding 1 and no bias."""
    return nn.Conv2d(in_planes, out_planes, kernel_size=3, stride=stride, padding=1, bias=False)


def conv1x1(in_planes: int, out_planes: int, stride: int = 1) -> nn.Conv2d:
    """1×1 convolution with no bias."""
    return nn.Conv2d(in_planes, out_planes, kernel_size=1, stride=stride, bias=False)


class BasicBlock(nn.Module):
    """Two 3×3 convs with GroupNorm, a residual connection, then ReLU."""

    expansion = 1

    def __init__(self, inplanes: int, planes: int, groups: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.convs = nn.Sequential(
            conv3x3(inplanes, planes, stride),
            nn.GroupNorm(groups, planes),
            nn.ReLU(inplace=True),
            conv3x3(planes, planes),
            nn.GroupNorm(groups, planes),
        )
        self.downsample = downsample
        self.relu = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        residual = x if self.downsample is None else self.downsample(x)
        return self.relu(self.convs(x) + residual)


class Bottleneck(nn.Module):
    """1×1 reduce, 3×3 (carrying the stride), 1×1 expand ×4, each with GroupNorm."""

    expansion = 4

    def __init__(self, inplanes: int, planes: int, groups: int, stride: int = 1, downsample: nn.Module | None = None):
        super().__init__()
        self.convs = nn.Sequential(
            conv1x1(inplanes, planes),
            nn.GroupNorm(groups, planes),
            nn.ReLU(inplace=True),
            conv3x3(planes, planes, stride),
            nn.GroupNorm(groups, planes),
            nn.ReLU(inplace=True),
            conv1x1(planes, planes * self.expansion),
            nn.GroupNorm(groups, planes * self.expansion),
        )
        self.downsample = downsample
        self.relu = nn.ReLU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        residual = x if self.downsample is None else self.downsample(x)
        return self.relu(self.convs(x) + residual)


class _ChannelsLastMaxPoolFunction(torch.autograd.Function):
    """Max-pool forward in channels-last memory, backward by PyTorch's NCHW kernel from the same indices."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, pool: nn.MaxPool2d) -> torch.Tensor:
        out, indices = F.max_pool2d(x.contiguous(memory_format=torch.channels_last), pool.kernel_size, pool.stride,
                                    pool.padding, pool.dilation, pool.ceil_mode, return_indices=True)
        indices = indices.contiguous()  # flat h*w positions per plane: the same numbers in either layout
        ctx.save_for_backward(x, indices)
        ctx.pool = pool
        return out.contiguous()

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad: torch.Tensor):
        x, indices = ctx.saved_tensors
        p = ctx.pool  # (nn.MaxPool2d fills a missing stride with the kernel size)
        grad_x = torch.ops.aten.max_pool2d_with_indices_backward(
            grad.contiguous(), x, _pair(p.kernel_size), _pair(p.stride), _pair(p.padding), _pair(p.dilation),
            p.ceil_mode, indices)
        return grad_x, None


class ChannelsLastMaxPool2d(nn.MaxPool2d):
    """``nn.MaxPool2d`` whose forward runs in channels-last memory; output in the input's layout.

    PyTorch's CPU max-pool over contiguous NCHW maps is slow, more than the
    two layout copies cost (BENCHMARKS.md "Speed paths", the rows
    ``model.channels_last_pool``; off, :attr:`channels_last` False, this
    is a plain ``nn.MaxPool2d``). With gradients the forward keeps the indices
    (the same flat positions in either layout) and the backward is PyTorch's
    NCHW max-pool backward from them, so outputs and gradients are identical
    to ``nn.MaxPool2d``'s (tested).
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        #: whether the forward runs in channels-last memory (model.channels_last_pool)
        self.channels_last = True

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.channels_last or x.dim() != 4 or self.return_indices \
                or x.is_contiguous(memory_format=torch.channels_last):
            return super().forward(x)
        if torch.is_grad_enabled() and x.requires_grad:
            return _ChannelsLastMaxPoolFunction.apply(x, self)
        return super().forward(x.contiguous(memory_format=torch.channels_last)).contiguous()


class ResNet(nn.Module):
    """A GroupNorm ResNet trunk without the classifier (stem + four stages).

    Args:
        in_channels: input channels (1 for depth).
        base_planes: planes of the first stage; stage ``i`` has ``base_planes · 2^i``
            (times the block's expansion at its output).
        groups: GroupNorm groups in every norm layer; must divide ``base_planes``.
        block: :class:`BasicBlock` or :class:`Bottleneck`.
        layers: blocks per stage, e.g. ``(2, 2, 2, 2)`` for ResNet-18.
    """

    def __init__(
        self,
        in_channels: int,
        base_planes: int,
        groups: int,
        block: type[BasicBlock] | type[Bottleneck],
        layers: tuple[int, int, int, int],
    ):
        super().__init__()
        if in_channels < 1:
            raise FalconInputError(f"must be >= 1, got {in_channels}", field="in_channels")
        if base_planes < 1 or groups < 1 or base_planes % groups != 0:
            raise FalconInputError(
                f"groups must be >= 1 and divide base_planes; got base_planes={base_planes}, groups={groups}",
                field="groups",
            )
        if len(layers) != 4 or any(n < 1 for n in layers):
            raise FalconInputError(f"need four positive block counts, got {tuple(layers)}", field="layers")
        self.stem = nn.Sequential(
            nn.Conv2d(in_channels, base_planes, kernel_size=7, stride=2, padding=3, bias=False),
            nn.GroupNorm(groups, base_planes),
        )
        self.maxpool = ChannelsLastMaxPool2d(kernel_size=3, stride=2, padding=1)
        # The stem's ReLU runs after the max-pool: ReLU is monotone, so relu(maxpool(x)) == maxpool(relu(x)),
        # gradients included (both send a window's gradient to its first maximum, or nowhere when it is <= 0),
        # on a map 4x smaller.
        self.stem_relu = nn.ReLU(inplace=True)
        self._inplanes = base_planes
        self.layer1 = self._make_stage(block, groups, base_planes, layers[0], stride=1)
        self.layer2 = self._make_stage(block, groups, base_planes * 2, layers[1], stride=2)
        self.layer3 = self._make_stage(block, groups, base_planes * 4, layers[2], stride=2)
        self.layer4 = self._make_stage(block, groups, base_planes * 8, layers[3], stride=2)
        self.final_channels = self._inplanes

    def _make_stage(self, block, groups: int, planes: int, blocks: int, stride: int) -> nn.Sequential:
        downsample = None
        if stride != 1 or self._inplanes != planes * block.expansion:
            downsample = nn.Sequential(
                conv1x1(self._inplanes, planes * block.expansion, stride),
                nn.GroupNorm(groups, planes * block.expansion),
            )
        stage = [block(self._inplanes, planes, groups, stride, downsample)]
        self._inplanes = planes * block.expansion
        stage += [block(self._inplanes, planes, groups) for _ in range(1, blocks)]
        return nn.Sequential(*stage)

    @staticmethod
    def output_spatial(size: int) -> int:
        """Side of the output map for an input side ``size`` (five stride-2 layers)."""
        for _ in range(5):
            size = math.ceil(size / 2)
        return size

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.stem_relu(self.maxpool(self.stem(x)))
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))


#: block type and blocks per stage of each supported depth
RESNET_LAYERS: dict[int, tuple[type[BasicBlock] | type[Bottleneck], tuple[int, int, int, int]]] = {
    18: (BasicBlock, (2, 2, 2, 2)),
    34: (BasicBlock, (3, 4, 6, 3)),
    50: (Bottleneck, (3, 4, 6, 3)),
}


def make_resnet(depth: int, in_channels: int, base_planes: int = 32, groups: int = 16) -> ResNet:
    """The GroupNorm ResNet of ``depth`` layers (18, 34 or 50)."""
    if depth not in RESNET_LAYERS:
        raise FalconInputError(f"unsupported ResNet depth {depth}; accepted: {sorted(RESNET_LAYERS)}", field="resnet_depth")
    block, layers = RESNET_LAYERS[depth]
    return ResNet(in_channels, base_planes, groups, block, layers)


def resnet18(in_channels: int, base_planes: int = 32, groups: int = 16) -> ResNet:
    """GroupNorm ResNet-18 (BasicBlock, 2-2-2-2)."""
    return make_resnet(18, in_channels, base_planes, groups)


def resnet34(in_channels: int, base_planes: int = 32, groups: int = 16) -> ResNet:
    """GroupNorm ResNet-34 (BasicBlock, 3-4-6-3)."""
    return make_resnet(34, in_channels, base_planes, groups)


def resnet50(in_channels: int, base_planes: int = 32, groups: int = 16) -> ResNet:
    """GroupNorm ResNet-50 (Bottleneck, 3-4-6-3), the Falcon release's encoder."""
    return make_resnet(50, in_channels, base_planes, groups)

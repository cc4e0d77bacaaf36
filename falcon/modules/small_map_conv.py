"""Convolutions over tiny feature maps run as one dense matrix product.

The last ResNet stage at 64² depth works on 2×2 maps (4×4 at 128²). There a
3×3 convolution is better written as what it is: a dense linear map from the
``C·h·w`` input values to the ``O·oh·ow`` outputs whose matrix repeats the
kernel's taps (zero where a tap falls in the padding). oneDNN's convolutions
are tuned for large maps; the single GEMM is also what autocast runs on the
AMX tiles. What it gains, on and off in one run: BENCHMARKS.md "Speed
paths", the rows ``model.small_map_convs``.

:class:`SmallMapConv2d` is an ``nn.Conv2d`` (same parameters, same state-dict
keys, checkpoints load either way) that takes the dense path on the CPU when
its input has exactly the spatial size it was built for and falls back to
``F.conv2d`` otherwise (on GPUs cuDNN handles small maps well), or always
when its :attr:`~SmallMapConv2d.dense` flag is off (``model.small_map_convs=false``,
set through :func:`falcon.modules.visual_encoder.set_encoder_speed_paths`). Without gradients (rollouts, evaluation) the dense matrix is cached
until the weight changes (its version counter moves with every optimizer step
or ``load_state_dict``). :func:`use_small_map_convs` swaps the convs of a
network whose output map is small enough, found by one probe forward.

>>> import torch
>>> conv = SmallMapConv2d(8, 4, kernel_size=3, padding=1, bias=False, input_hw=(2, 2))
>>> x = torch.randn(64, 8, 2, 2)
>>> torch.allclose(conv(x), torch.nn.functional.conv2d(x, conv.weight, padding=1), atol=1e-5)
True
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["SmallMapConv2d", "use_small_map_convs", "dense_supported", "dense_tap_index", "MAX_OUTPUT_CELLS", "MIN_FP32_BATCH"]

#: largest output map (oh·ow cells) that takes the dense path (4×4 outputs lost to oneDNN when measured)
MAX_OUTPUT_CELLS = 4
#: in plain fp32 the dense path pays off from this batch size on (at 16 oneDNN's conv is faster); under autocast always
MIN_FP32_BATCH = 64


def dense_tap_index(input_hw: tuple[int, int], kernel: tuple[int, int], stride: tuple[int, int],
                    padding: tuple[int, int]) -> tuple[torch.Tensor, tuple[int, int]]:
    """For each (output cell, input cell) pair, the kernel tap joining them, or ``kh·kw`` (no tap).

    Returns the ``(oh·ow, h·w)`` long tensor and the output size ``(oh, ow)``.
    """
    (h, w), (kh, kw), (sh, sw), (ph, pw) = input_hw, kernel, stride, padding
    oh, ow = (h + 2 * ph - kh) // sh + 1, (w + 2 * pw - kw) // sw + 1
    qi, qj = torch.meshgrid(torch.arange(oh), torch.arange(ow), indexing="ij")
    pi, pj = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
    ki = pi.reshape(1, -1) - (qi.reshape(-1, 1) * sh - ph)  # (Q, P) tap row joining q and p
    kj = pj.reshape(1, -1) - (qj.reshape(-1, 1) * sw - pw)
    valid = (ki >= 0) & (ki < kh) & (kj >= 0) & (kj < kw)
    return torch.where(valid, ki * kw + kj, kh * kw), (oh, ow)


def dense_supported(conv: nn.Conv2d) -> bool:
    """Whether the dense path can run ``conv``: no groups, no dilation, zero padding given as sizes."""
    return conv.groups == 1 and conv.dilation == (1, 1) and conv.padding_mode == "zeros" and isinstance(conv.padding, tuple)


class SmallMapConv2d(nn.Conv2d):
    """``nn.Conv2d`` that runs as one dense GEMM on inputs of size ``input_hw`` (see the module docstring).

    Groups and dilation other than 1 are not supported on the dense path (they
    use ``F.conv2d``); nor is a non-zero padding mode.
    """

    def __init__(self, *args, input_hw: tuple[int, int], **kwargs):
        super().__init__(*args, **kwargs)
        self.input_hw = (int(input_hw[0]), int(input_hw[1]))
        self.dense_ok = dense_supported(self)
        index, self.output_hw = dense_tap_index(self.input_hw, self.kernel_size, self.stride, self.padding) \
            if self.dense_ok else (torch.zeros(0, 0, dtype=torch.long), (0, 0))
        kk = self.kernel_size[0] * self.kernel_size[1]
        onehot = F.one_hot(index, kk + 1)[..., :kk].permute(2, 0, 1).float()  # (k, Q, P)
        self.register_buffer("tap_onehot", onehot, persistent=False)
        self._cache: tuple[tuple, torch.Tensor] | None = None
        #: whether the dense path may run (model.small_map_convs); off, this is a plain nn.Conv2d
        self.dense = True

    @classmethod
    def from_conv(cls, conv: nn.Conv2d, input_hw: tuple[int, int]) -> "SmallMapConv2d":
        """A copy of ``conv`` (sharing its parameters) with the dense path for ``input_hw`` inputs."""
        new = cls(conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride, conv.padding, conv.dilation,
                  conv.groups, conv.bias is not None, conv.padding_mode, input_hw=input_hw,
                  device=conv.weight.device, dtype=conv.weight.dtype)
        new.weight = conv.weight
        new.bias = conv.bias
        return new

    def dense_weight(self) -> torch.Tensor:
        """The ``(O·oh·ow, C·h·w)`` matrix of the convolution over ``input_hw`` maps (differentiable in the weight).

        ``W[o, q, c, p] = sum_k w[o, c, k] · T[k, q, p]`` with the fixed 0/1
        tap tensor ``T`` (one contraction; its backward is one too, where a
        gather's would be a slow scatter-add).
        """
        o, c = self.out_channels, self.in_channels
        taps = self.tap_onehot.to(self.weight.dtype)
        dense = torch.einsum("ock,kqp->oqcp", self.weight.reshape(o, c, -1), taps)
        return dense.reshape(o * taps.shape[1], c * taps.shape[2])

    def _cached_dense_weight(self) -> torch.Tensor:
        autocast = torch.is_autocast_enabled(self.weight.device.type)
        dtype = torch.get_autocast_dtype(self.weight.device.type) if autocast else self.weight.dtype
        w = self.weight.detach()
        key = (w.data_ptr(), w._version, dtype, float(w.reshape(-1)[::61].sum()))
        if self._cache is None or self._cache[0] != key:
            self._cache = (key, self.dense_weight().to(dtype))
        return self._cache[1]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not (self.dense and self.dense_ok) or x.dim() != 4 or x.device.type != "cpu" or tuple(x.shape[-2:]) != self.input_hw \
                or (x.shape[0] < MIN_FP32_BATCH and not torch.is_autocast_enabled(x.device.type)):
            return super().forward(x)
        if torch.is_grad_enabled() and self.weight.requires_grad:
            self._cache = None
            dense = self.dense_weight()
        else:
            dense = self._cached_dense_weight()
        y = torch.matmul(x.reshape(x.shape[0], -1), dense.t())  # autocast (if on) casts both to its dtype
        y = y.view(x.shape[0], self.out_channels, *self.output_hw)
        if self.bias is not None:
            y = y + self.bias.view(1, -1, 1, 1).to(y.dtype)
        return y


def use_small_map_convs(net: nn.Module, example: torch.Tensor, max_output_cells: int = MAX_OUTPUT_CELLS) -> int:
    """Swap every ``nn.Conv2d`` in ``net`` whose output map has ``<= max_output_cells`` cells (1×1 kernels excepted) for a :class:`SmallMapConv2d`.

    The map sizes come from one forward of ``example`` (a batch of one input
    is enough). Parameters are shared, not copied, so the state dict and the
    optimizer see the same tensors. Returns how many convs were swapped.
    """
    sizes: dict[str, tuple[tuple[int, int], tuple[int, int]]] = {}
    hooks = [m.register_forward_hook(lambda mod, inp, out, name=name: sizes.__setitem__(name, (tuple(inp[0].shape[-2:]),
                                                                                                 tuple(out.shape[-2:]))))
             for name, m in net.named_modules() if type(m) is nn.Conv2d]
    try:
        with torch.no_grad():
            net(example)
    finally:
        for h in hooks:
            h.remove()
    swapped = 0
    for name, (in_hw, out_hw) in sizes.items():
        conv = net.get_submodule(name)
        # a 1x1 conv is already one small GEMM per cell: oneDNN beats its mostly-zero dense matrix
        if out_hw[0] * out_hw[1] > max_output_cells or not dense_supported(conv) or conv.kernel_size == (1, 1):
            continue
        parent_name, _, attr = name.rpartition(".")
        parent = net.get_submodule(parent_name) if parent_name else net
        setattr(parent, attr, SmallMapConv2d.from_conv(conv, in_hw))
        swapped += 1
    return swapped

"""The planar lidar's encoder: 1-D convolutions with circular padding, since the scan wraps around.

::

    lidar (.., C, N) -> 3 x [Conv1d, circular padding, stride 2, ReLU] (32, 64, 64 channels)
        -> flatten -> Linear -> hidden -> ReLU

Beam ``N - 1`` neighbours beam 0 (the scan covers 360°, :mod:`falcon.sim.camera.lidar`),
so each conv pads circularly: an obstacle straight behind the robot looks the
same whichever end of the array it falls on. The flatten keeps the bearing
(where around the robot a feature is), which a pooled encoder would lose. Its
output width is the variant's ``hidden_size``, like the depth encoders', and the
trunk concatenates it with the depth features when both sensors are present
(:class:`~falcon.modules.recurrent_core.ObservationEncoder`). Runs in fp32
(``model.precision`` switches the depth encoders only: this one costs a few
per cent of them). Accepts any number of leading batch dims.

>>> import torch
>>> enc = LidarEncoder(1, 360, hidden_size=64)
>>> enc(torch.rand(4, 7, 1, 360)).shape
torch.Size([4, 7, 64])
"""

from __future__ import annotations

import torch
from torch import nn

from falcon.errors import FalconInputError

__all__ = ["LidarEncoder", "LIDAR_LAYERS", "lidar_output_length"]

#: (out_channels, kernel, stride) of the conv layers; padding (kernel - 1) // 2 beams, circular
LIDAR_LAYERS = ((32, 5, 2), (64, 5, 2), (64, 3, 2))


def lidar_output_length(beams: int) -> int | None:
    """Beams left after :data:`LIDAR_LAYERS`, or None when a layer's circular padding exceeds its input."""
    n = int(beams)
    for _, kernel, stride in LIDAR_LAYERS:
        pad = (kernel - 1) // 2
        if n < 1 or pad > n:  # torch's circular padding wraps at most once
            return None
        n = (n + 2 * pad - kernel) // stride + 1
    return n if n >= 1 else None


class LidarEncoder(nn.Module):
    """Circular 1-D convs + Linear over a lidar scan ``(.., C, N)``, see the module docstring."""

    def __init__(self, in_channels: int, beams: int, hidden_size: int):
        super().__init__()
        length = lidar_output_length(beams)
        if in_channels < 1 or length is None:
            raise FalconInputError(f"lidar shape must be (C, N) with C >= 1 and N enough beams for the circular convs (any "
                                   f"env.lidar_beams >= 8 is), got {(in_channels, beams)}",
                                   field="observation_spec.lidar")
        self.in_channels, self.beams = int(in_channels), int(beams)
        layers: list[nn.Module] = []
        c = self.in_channels
        for out_c, kernel, stride in LIDAR_LAYERS:
            layers += [nn.Conv1d(c, out_c, kernel, stride=stride, padding=(kernel - 1) // 2, padding_mode="circular"),
                       nn.ReLU(inplace=True)]
            c = out_c
        self.convs = nn.Sequential(*layers)
        self.feature_shape = (c, length)
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(c * length, hidden_size), nn.ReLU(inplace=True))
        self.out_features = hidden_size

    def forward(self, lidar: torch.Tensor) -> torch.Tensor:
        lead = lidar.shape[:-2]
        x = lidar.reshape(-1, *lidar.shape[-2:])
        return self.fc(self.convs(x)).reshape(*lead, self.out_features)

"""Parameter counts of ``falcon`` and ``falcon_mini`` against a hand count, layer by layer.

The expected numbers are computed here from the architecture's description
(SPEC §5, habitat-baselines' GroupNorm ResNet) with per-layer formulas, not by
calling the project's code; the documented command
``python -m falcon.modules.param_count`` must print the same numbers.
"""

from __future__ import annotations

import pytest

from falcon.modules.param_count import count_parameters, main, numel
from policy_specs import single_thread  # noqa: F401 (autouse fixture)


def conv(k: int, cin: int, cout: int) -> int:  # bias-free conv
    return k * k * cin * cout


def gn(c: int) -> int:  # GroupNorm affine weight + bias
    return 2 * c


def linear(i: int, o: int) -> int:
    return i * o + o


def lstm(inp: int, hidden: int, layers: int, directions: int = 1) -> int:
    total = 0
    for layer in range(layers):
        x = inp if layer == 0 else hidden * directions
        total += directions * (4 * hidden * (x + hidden) + 8 * hidden)  # W_ih, W_hh, b_ih, b_hh
    return total


def resnet(depth: int, base: int = 32) -> tuple[int, int]:
    """(parameters, output channels) of the GroupNorm ResNet-18/50 on 1-channel input."""
    blocks, expansion = {18: ([2, 2, 2, 2], 1), 50: ([3, 4, 6, 3], 4)}[depth]
    n = conv(7, 1, base) + gn(base)
    inp = base
    for stage, count in enumerate(blocks):
        planes = base * 2**stage
        out = planes * expansion
        for b in range(count):
            stride = 2 if stage > 0 and b == 0 else 1
            if expansion == 1:  # BasicBlock: 3x3, 3x3
                n += conv(3, inp, planes) + gn(planes) + conv(3, planes, planes) + gn(planes)
            else:  # Bottleneck: 1x1, 3x3, 1x1 (x4)
                n += conv(1, inp, planes) + gn(planes) + conv(3, planes, planes) + gn(planes) + conv(1, planes, out) + gn(out)
            if stride != 1 or inp != out:  # projection shortcut
                n += conv(1, inp, out) + gn(out)
            inp = out
    return n, inp


def hand_count(depth: int, hidden: int, size: int) -> dict[str, int]:
    backbone, channels = resnet(depth)
    side = size // 32  # five stride-2 layers
    compressed = round(2048 / side**2)  # the 3x3 compression conv keeps ~2048 features
    return {
        "depth encoder: backbone": backbone,
        "depth encoder: compression": conv(3, channels, compressed) + gn(compressed),
        "depth encoder: linear": linear(compressed * side * side, hidden),
        "point-goal encoder": linear(3, 32),
        "prev-action embedding": 5 * 32,
        "LSTM core": lstm(hidden + 32 + 32, hidden, 2),
        "actor head": linear(hidden, 4),
        "critic head": linear(hidden, 1),
    }


def attention_block(width: int) -> int:  # MultiheadAttention in/out projections + LayerNorm
    return 3 * width * width + 3 * width + linear(width, width) + 2 * width


CASES = [("falcon", 50, 512, 128), ("falcon_mini", 18, 128, 128), ("falcon", 50, 512, 64), ("falcon_mini", 18, 128, 256)]


@pytest.mark.parametrize("variant,depth,hidden,size", CASES)
def test_policy_parameters_match_the_hand_count(variant, depth, hidden, size):
    expected = hand_count(depth, hidden, size)
    got = count_parameters(variant, size, aux_heads=())
    for part, n in expected.items():
        assert got[part] == n, part
    assert got["policy total"] == sum(expected.values())


def test_release_resnet50_numbers():
    """Orders of magnitude worth knowing: ResNet-50 at half width (32 base planes) is ~5.9 M parameters."""
    backbone, channels = resnet(50)
    assert channels == 1024 and 5.8e6 < backbone < 6.0e6
    assert resnet(18)[1] == 256


def test_aux_head_counts():
    got = count_parameters("falcon_mini", 128, aux_heads=("count", "trajectory"))
    h, latent, m, horizon = 128, 128, 6, 5
    count = lstm(latent, h, 1) + attention_block(h) + linear(h, h) + linear(h, m + 1)
    traj_in = latent + (m + 1) + 2 * m
    traj = lstm(traj_in, h, 2, directions=2) + attention_block(2 * h) + linear(2 * h, h) + linear(h, m * horizon * 2)
    assert got["aux head: count"] == count
    assert got["aux head: trajectory"] == traj
    assert got["aux heads total"] == count + traj


def test_documented_command_prints_the_hand_count(capsys):
    assert main(["--variants", "falcon", "falcon_mini", "--size", "128"]) == 0
    out = capsys.readouterr().out
    rows = {line.split("|")[1].strip(): line.split("|")[2:4] for line in out.splitlines() if line.startswith("| ")}
    for col, (depth, hidden) in enumerate([(50, 512), (18, 128)]):
        expected = hand_count(depth, hidden, 128)
        assert int(rows["policy total"][col].strip().replace(",", "")) == sum(expected.values())
        assert int(rows["LSTM core"][col].strip().replace(",", "")) == expected["LSTM core"]


def test_bad_variant_exits_2(capsys):
    assert main(["--variants", "resnet9000"]) == 2
    assert "accepted" in capsys.readouterr().err


def test_numel_counts_shared_parameters_once():
    from torch import nn

    shared = nn.Linear(3, 3)
    assert numel(nn.Sequential(shared, shared)) == 12

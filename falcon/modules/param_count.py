"""Parameter counts per policy variant and per part.

Run::

    python -m falcon.modules.param_count                 # all variants, 128² depth (the env default)
    python -m falcon.modules.param_count --size 256 --avg-pool --variants falcon

It prints a markdown table: the depth encoder's backbone, compression conv
and Linear, the point-goal encoder, the previous-action embedding, the LSTM
core, actor and critic heads, the policy total, then each auxiliary head
(sized on the variant's latent) and their total. The networks are built from
specs shaped like the env's (depth ``(1, size, size)``, 4 actions).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import torch
from torch import nn
from torchrl.data import Bounded, Categorical, Composite, Unbounded

from falcon import keys
from falcon.auxiliary.registry import aux_head_names, build_aux_heads
from falcon.errors import FalconInputError
from falcon.modules.actor_critic import build_policy
from falcon.modules.variants import VARIANTS, PolicyVariant, get_variant

__all__ = ["count_parameters", "numel", "main"]


def numel(module: nn.Module) -> int:
    """Number of parameters of ``module`` (each shared tensor once)."""
    return sum(p.numel() for p in module.parameters())


def count_parameters(
    variant: str | PolicyVariant,
    image_size: int = 128,
    num_actions: int = 4,
    aux_heads: Sequence[str] | None = None,
    **variant_overrides,
) -> dict[str, int]:
    """Parameters per part of ``variant`` for ``image_size``² depth (``aux_heads`` None: every registered head)."""
    if aux_heads is None:
        aux_heads = aux_head_names()
    obs = Composite(
        {
            keys.DEPTH: Bounded(0.0, 1.0, (1, image_size, image_size)),
            keys.POINTGOAL: Unbounded((3,)),
            keys.PREV_ACTION: Categorical(num_actions + 1),
        }
    )
    with torch.no_grad():
        net = build_policy(obs, Categorical(num_actions), variant, **variant_overrides)
    enc = net.trunk.encoder
    depth = enc.depth_encoder
    backbone = depth.backbone if hasattr(depth, "backbone") else depth.convs
    counts = {
        "depth encoder: backbone": numel(backbone),
        "depth encoder: compression": numel(depth.compression) if hasattr(depth, "compression") else 0,
        "depth encoder: linear": numel(depth.fc),
        "point-goal encoder": numel(enc.goal_encoder),
        "prev-action embedding": numel(enc.action_embedding),
        "LSTM core": numel(net.trunk.lstm),
        "actor head": numel(net.actor_head),
        "critic head": numel(net.critic_head),
    }
    counts["policy total"] = numel(net.network)
    if aux_heads:
        heads = build_aux_heads(list(aux_heads), latent_size=net.variant.hidden_size)
        for name in aux_heads:
            counts[f"aux head: {name}"] = numel(heads[name])
        counts["aux heads total"] = numel(heads)
    return counts


def main(argv: Sequence[str] | None = None) -> int:
    """Prints the parameter table; returns the exit code (2 on bad input)."""
    parser = argparse.ArgumentParser(prog="python -m falcon.modules.param_count", description=__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="*", default=list(VARIANTS), help=f"variants to count (default: {list(VARIANTS)})")
    parser.add_argument("--size", type=int, default=128, help="depth image side, pixels (default 128)")
    parser.add_argument("--avg-pool", action="store_true", help="2x average-pool the depth first (the release: 256 -> 128)")
    args = parser.parse_args(argv)
    try:
        if args.size < 1:
            raise FalconInputError(f"must be >= 1, got {args.size}", field="--size")
        overrides = {"avg_pool": True} if args.avg_pool else {}
        columns = {name: count_parameters(get_variant(name, **overrides), args.size) for name in args.variants}
    except FalconInputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    parts = list(next(iter(columns.values()))) if columns else []
    print(f"Parameters, depth {args.size}x{args.size}{' (2x avg-pooled)' if args.avg_pool else ''}, 4 actions\n")
    print("| part | " + " | ".join(columns) + " |")
    print("|---|" + "---:|" * len(columns))
    for part in parts:
        print(f"| {part} | " + " | ".join(f"{c[part]:,}" for c in columns.values()) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

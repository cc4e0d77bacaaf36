"""Named policy network sizes: the registry behind ``model.variant`` in the config.

SPEC §5: ``falcon`` is the release's network (GroupNorm ResNet-50, 32 base
planes, 16 groups, compression to ~2048 features, hidden 512, 2-layer LSTM);
``falcon_mini`` the release's "mini" (ResNet-18, hidden 128); ``tiny`` a small
CNN for fast CPU runs and tests.

>>> get_variant("falcon_mini").resnet_depth, get_variant("falcon_mini").hidden_size
(18, 128)
>>> get_variant("tiny", hidden_size=32).hidden_size
32
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from falcon.errors import FalconInputError

__all__ = ["PolicyVariant", "VARIANTS", "get_variant", "ENCODERS"]

#: visual encoder kinds a variant may name
ENCODERS = ("resnet", "cnn")


@dataclass(frozen=True)
class PolicyVariant:
    """Sizes of the policy network; everything else comes from the env's specs."""

    name: str  # registry name, for logs and checkpoints
    encoder: str = "resnet"  # "resnet" (GroupNorm ResNet) or "cnn" (3-conv CNN, see visual_encoder.py)
    resnet_depth: int = 50  # 18, 34 or 50 (resnet encoder only)
    base_planes: int = 32  # planes of the first ResNet stage
    groups: int = 16  # GroupNorm groups in the ResNet; must divide base_planes
    avg_pool: bool = False  # 2x average-pool the depth first (the release: 256² -> 128²)
    compressed_features: int = 2048  # target flat size of the 3x3 compression conv (resnet only)
    hidden_size: int = 512  # visual Linear output and LSTM hidden size; the latent δ_R width
    goal_embed: int = 32  # Linear(3 -> goal_embed) point-goal encoder width
    action_embed: int = 32  # Embedding(n_prev_actions, action_embed) width
    lstm_layers: int = 2  # stacked LSTM layers of the recurrent core

    def __post_init__(self) -> None:
        where = f"model.variant '{self.name}'"
        if self.encoder not in ENCODERS:
            raise FalconInputError(f"unknown encoder {self.encoder!r}; accepted: {list(ENCODERS)}", path=where, field="encoder")
        if self.encoder == "resnet":
            if self.resnet_depth not in (18, 34, 50):
                raise FalconInputError(f"got {self.resnet_depth}; accepted: 18, 34, 50", path=where, field="resnet_depth")
            if self.base_planes < 1 or self.groups < 1 or self.base_planes % self.groups:
                raise FalconInputError(
                    f"groups ({self.groups}) must be >= 1 and divide base_planes ({self.base_planes})", path=where, field="groups"
                )
            if self.compressed_features < 1:
                raise FalconInputError(f"must be >= 1, got {self.compressed_features}", path=where, field="compressed_features")
        for field in ("hidden_size", "goal_embed", "action_embed", "lstm_layers"):
            value = getattr(self, field)
            if not isinstance(value, int) or value < 1:
                raise FalconInputError(f"must be a positive integer, got {value!r}", path=where, field=field)


VARIANTS: dict[str, PolicyVariant] = {
    "falcon": PolicyVariant("falcon", encoder="resnet", resnet_depth=50, base_planes=32, groups=16, hidden_size=512),
    "falcon_mini": PolicyVariant("falcon_mini", encoder="resnet", resnet_depth=18, base_planes=32, groups=16, hidden_size=128),
    "tiny": PolicyVariant("tiny", encoder="cnn", hidden_size=64),
}


def get_variant(variant: str | PolicyVariant, **overrides) -> PolicyVariant:
    """The registered variant ``variant`` (or the given one) with ``overrides`` applied.

    Raises :class:`FalconInputError` naming the accepted names or fields.
    """
    if isinstance(variant, PolicyVariant):
        base = variant
    elif variant in VARIANTS:
        base = VARIANTS[variant]
    else:
        raise FalconInputError(f"unknown variant {variant!r}; accepted: {sorted(VARIANTS)}", field="model.variant")
    fields = {f.name for f in dataclasses.fields(PolicyVariant)} - {"name"}
    unknown = set(overrides) - fields
    if unknown:
        raise FalconInputError(f"unknown field(s) {sorted(unknown)}; accepted: {sorted(fields)}", field="model.variant")
    return dataclasses.replace(base, **overrides) if overrides else base

"""The ``aux`` config group's schema: every default of the auxiliary heads is written here (conf/aux/ holds changes).

Heads and losses built from Python without a config (tests, benchmarks,
:func:`falcon.auxiliary.registry.build_aux_heads`) take their defaults from these
fields, so each value is written once.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class AuxConfig:
    """Auxiliary heads and losses (SPEC §6 SPM heads, §9 Proximity-Aware heads).

    ``packed_episodes``, ``fused_attention`` and ``group_by_length`` are speed
    paths of the heads: each computes the same function as the plain code
    (tests/test_head_speed_paths.py, tests/test_speed_path_toggles.py), and
    false switches it off. On/off: BENCHMARKS.md, the SPM heads rows of
    ``aux.packed_episodes`` and ``aux.fused_attention`` (benchmarks/heads_cost.py, in the training benchmark)
    and the "Speed paths" rows of ``aux.group_by_length``.
    """

    heads: list = field(default_factory=list)  # names registered in falcon/auxiliary/registry.py (count | position | trajectory | risk | compass)
    beta_aux: float = 0.1  # β_aux in L_total = β_main·L_main + β_aux·L_aux (SPEC §6)
    hidden_size: int = 128  # LSTM / MLP width inside each head
    num_heads: int = 4  # attention heads inside each head (must divide hidden_size)
    num_sectors: int = 8  # compass sectors of the Proximity-Aware social compass
    loss_kwargs: dict = field(default_factory=dict)  # per-head loss options {head: {option: value}}, e.g. +aux.loss_kwargs.risk.risk_distance=1.5
    group_by_length: bool = True  # padded episode segments run in groups of similar length (when packed_episodes is off)
    packed_episodes: bool = True  # each row's episodes back to back, one LSTM call per layer (falcon/modules/sequence_head.py)
    fused_attention: bool = True  # attention through scaled_dot_product_attention, same parameters (falcon/modules/attention.py)

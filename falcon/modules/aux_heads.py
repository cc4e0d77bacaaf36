"""Auxiliary heads by config name: the builder and names of the one registry, :mod:`falcon.auxiliary.registry`.

>>> heads = build_aux_heads(["count", "trajectory"], latent_size=64)
>>> sorted(heads)
['count', 'trajectory']

The heads are training-only modules (SPEC §6): keep their parameters in a
separate ``state_dict`` entry from the policy's, so that evaluation loads a
policy checkpoint without them. A new head is registered in
:mod:`falcon.auxiliary.registry`, not here.
"""

from __future__ import annotations

from falcon.auxiliary.registry import AUX_HEAD_NAMES, build_aux_heads, heads_of_family

__all__ = ["AUX_HEAD_NAMES", "SPM_HEADS", "PROXIMITY_HEADS", "build_aux_heads"]

SPM_HEADS = heads_of_family("spm")  # Falcon's heads (SPEC §6)
PROXIMITY_HEADS = heads_of_family("proximity")  # the Proximity-Aware baseline's heads (SPEC §9)

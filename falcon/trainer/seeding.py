"""Seeds of a run: the global RNGs at start and the env's seed for each checkpoint segment."""

from __future__ import annotations

import random

import numpy as np
import torch


def seed_everything(seed: int) -> None:
    """Seeds python's ``random``, numpy's global RNG and torch."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def segment_seed(seed: int, update: int) -> int:
    """The env seed of the segment starting at ``update`` (distinct per (seed, update), stable across runs)."""
    return int(np.random.SeedSequence([int(seed), int(update)]).generate_state(1, dtype=np.uint32)[0])

"""How many humans an episode gets, from the navigable area they share (SPEC §3).

The paper groups scenes by area but does not publish its bins; the defaults are
SPEC §3's: below 40 m² 1-2 humans, 40-80 m² 2-3, 80-150 m² 3-4, 150-300 m² 4-5,
from 300 m² 5-6, never more than ``max_humans`` (M = 6).

>>> import numpy as np
>>> bins = PopulationBins()
>>> humans_for_area(100.0, bins, np.random.default_rng(0)) in (3, 4)
True
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from falcon.errors import FalconInputError


@dataclass(frozen=True)
class PopulationBins:
    """Area bins and the inclusive human-count range drawn uniformly in each bin.

    Bin ``k`` covers ``edges_m2[k-1] <= area < edges_m2[k]`` (bin 0 starts at
    0 m², the last bin has no upper edge), so ``len(counts) == len(edges_m2) + 1``.
    """

    edges_m2: tuple[float, ...] = (40.0, 80.0, 150.0, 300.0)  # upper bin edges, m², strictly increasing
    counts: tuple[tuple[int, int], ...] = field(
        default_factory=lambda: ((1, 2), (2, 3), (3, 4), (4, 5), (5, 6))
    )  # (min, max) humans per bin, inclusive, within 0..max_humans
    max_humans: int = 6  # M, the most humans any episode holds

    def __post_init__(self) -> None:
        # Accept lists from YAML/JSON but store tuples so the config stays hashable.
        object.__setattr__(self, "edges_m2", tuple(float(e) for e in self.edges_m2))
        object.__setattr__(self, "counts", tuple(tuple(int(v) for v in c) for c in self.counts))
        where = "population bins"
        if not isinstance(self.max_humans, int) or self.max_humans < 0:
            raise FalconInputError(f"must be an integer >= 0, got {self.max_humans!r}", path=where, field="max_humans")
        edges = np.asarray(self.edges_m2)
        if edges.size and (not np.all(np.isfinite(edges)) or edges[0] <= 0 or np.any(np.diff(edges) <= 0)):
            raise FalconInputError(
                f"must be positive, finite and strictly increasing (m²), got {list(self.edges_m2)}",
                path=where,
                field="edges_m2",
            )
        if len(self.counts) != len(self.edges_m2) + 1:
            raise FalconInputError(
                f"needs one (min, max) pair per bin: {len(self.edges_m2)} edges make "
                f"{len(self.edges_m2) + 1} bins, got {len(self.counts)} pairs",
                path=where,
                field="counts",
            )
        for k, pair in enumerate(self.counts):
            if len(pair) != 2 or not (0 <= pair[0] <= pair[1] <= self.max_humans):
                raise FalconInputError(
                    f"bin {k} has {list(pair)}; each pair must be [min, max] with "
                    f"0 <= min <= max <= max_humans ({self.max_humans})",
                    path=where,
                    field="counts",
                )

    def count_range(self, area_m2: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Inclusive (min, max) human counts for each area (m²); arrays shaped like ``area_m2``."""
        area = np.asarray(area_m2, dtype=np.float64)
        if np.any(~np.isfinite(area)) or np.any(area < 0):
            raise FalconInputError(f"navigable area must be finite and >= 0 m², got {area_m2!r}", field="area_m2")
        k = np.searchsorted(np.asarray(self.edges_m2), area, side="right")
        table = np.asarray(self.counts, dtype=np.int64)
        return table[k, 0], table[k, 1]


DEFAULT_BINS = PopulationBins()


def humans_for_area(area_m2: float | np.ndarray, bins: PopulationBins, rng: np.random.Generator) -> int | np.ndarray:
    """Draw the number of humans for a navigable area (m²), uniform within its bin's range.

    A scalar area gives an ``int``; an array gives an int64 array of the same shape.
    """
    lo, hi = bins.count_range(area_m2)
    n = rng.integers(lo, hi + 1)
    return int(n) if np.ndim(area_m2) == 0 else np.asarray(n, dtype=np.int64)

"""Human count per episode from navigable area (SPEC §3 bins)."""

from __future__ import annotations

import numpy as np
import pytest

from falcon.sim.crowd.population import DEFAULT_BINS, PopulationBins, humans_for_area
from falcon.errors import FalconInputError


@pytest.mark.parametrize(
    ("area", "allowed"),
    [(0.0, {1, 2}), (39.9, {1, 2}), (40.0, {2, 3}), (79.0, {2, 3}), (80.0, {3, 4}), (149.0, {3, 4}),
     (150.0, {4, 5}), (299.0, {4, 5}), (300.0, {5, 6}), (5000.0, {5, 6})],
)
def test_default_bins_follow_spec(area, allowed):
    rng = np.random.default_rng(0)
    drawn = {humans_for_area(area, DEFAULT_BINS, rng) for _ in range(200)}
    assert drawn == allowed  # both ends of each range occur, nothing else


def test_array_areas_and_seeding():
    areas = np.array([10.0, 60.0, 100.0, 200.0, 400.0])
    a = humans_for_area(areas, DEFAULT_BINS, np.random.default_rng(3))
    b = humans_for_area(areas, DEFAULT_BINS, np.random.default_rng(3))
    assert a.shape == (5,) and a.dtype == np.int64
    np.testing.assert_array_equal(a, b)
    lo, hi = DEFAULT_BINS.count_range(areas)
    assert np.all((lo <= a) & (a <= hi))
    assert isinstance(humans_for_area(10.0, DEFAULT_BINS, np.random.default_rng(0)), int)


def test_custom_bins():
    bins = PopulationBins(edges_m2=[50], counts=[[0, 0], [3, 3]], max_humans=3)
    rng = np.random.default_rng(0)
    assert humans_for_area(49.0, bins, rng) == 0
    assert humans_for_area(50.0, bins, rng) == 3


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        (dict(edges_m2=(80.0, 40.0), counts=((1, 2), (2, 3), (3, 4))), "edges_m2"),
        (dict(edges_m2=(40.0, 40.0), counts=((1, 2), (2, 3), (3, 4))), "edges_m2"),
        (dict(edges_m2=(-1.0,), counts=((1, 2), (2, 3))), "edges_m2"),
        (dict(edges_m2=(40.0,), counts=((1, 2),)), "counts"),
        (dict(edges_m2=(40.0,), counts=((1, 2), (3, 7))), "counts"),
        (dict(edges_m2=(40.0,), counts=((2, 1), (3, 4))), "counts"),
        (dict(edges_m2=(40.0,), counts=((-1, 1), (3, 4))), "counts"),
        (dict(max_humans=-1), "max_humans"),
    ],
)
def test_bad_bins_raise_one_clear_error(kwargs, field):
    with pytest.raises(FalconInputError, match=field):
        PopulationBins(**kwargs)


def test_bad_area_raises():
    with pytest.raises(FalconInputError, match="area"):
        humans_for_area(-1.0, DEFAULT_BINS, np.random.default_rng(0))

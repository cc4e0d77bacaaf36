"""A grid too large to build is refused from its size, before anything is allocated."""

from __future__ import annotations

import time
import tracemalloc

import numpy as np
import pytest
import trimesh

from falcon.cli.data import main
from falcon.errors import FalconInputError
from falcon.sim.navigation import occupancy
from falcon.sim.navigation.navgrid import build_navgrid
from falcon.sim.scenes.topdown import load_topdown, scene_from_topdown


def square_floor(side_m: float) -> trimesh.Trimesh:
    """Two up-facing triangles, ``side_m`` metres across (project frame, z up)."""
    v = [[0, 0, 0], [side_m, 0, 0], [side_m, side_m, 0], [0, side_m, 0]]
    return trimesh.Trimesh(vertices=v, faces=[[0, 1, 2], [0, 2, 3]], process=False)


def test_a_mesh_20_km_across_is_refused_quickly_without_allocating():
    tracemalloc.start()
    start = time.perf_counter()
    try:
        with pytest.raises(FalconInputError) as info:
            build_navgrid(square_floor(20_000.0), cell=0.05)
        elapsed = time.perf_counter() - start
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    message = str(info.value)
    assert "400002 x 400002 cells" in message and "160,001,600,004 cells" in message
    assert "TiB" in message and f"limit of {occupancy.MAX_GRID_CELLS:,} cells" in message
    assert elapsed < 1.0 and peak < 10 * 2**20


def test_the_limit_is_a_keyword_and_the_default_fits_a_large_building():
    mesh = square_floor(10.0)  # 202 x 202 cells at 5 cm
    assert build_navgrid(mesh, cell=0.05, max_cells=202 * 202).shape == (202, 202)
    with pytest.raises(FalconInputError, match="over the limit of 40,000 cells"):
        build_navgrid(mesh, cell=0.05, max_cells=40_000)
    # A 500 m square at 5 cm is within the default.
    occupancy.check_grid_size((10_000, 10_000), 0.05)


def test_a_huge_or_wrapped_extent_and_bad_cells_are_input_errors():
    with pytest.raises(FalconInputError, match="over the limit"):
        build_navgrid(square_floor(1e20))  # past int64 cells: must not wrap to a small count
    with pytest.raises(FalconInputError, match="cell must be a positive length"):
        build_navgrid(square_floor(10.0), cell=0.0)
    bad = square_floor(10.0)
    bad.vertices[0, 0] = np.nan
    with pytest.raises(FalconInputError, match="non-finite"):
        build_navgrid(bad)


def test_top_down_maps_are_checked_before_their_data_is_read(tmp_path):
    path = tmp_path / "map.npy"
    np.save(path, np.zeros((30, 40), dtype=np.int8))
    with pytest.raises(FalconInputError, match=r"map.npy: the top-down map would be 40 x 30 cells .* limit of 1,000"):
        load_topdown(path, max_cells=1_000)
    with pytest.raises(FalconInputError, match="top-down map would be 40 x 30 cells"):
        scene_from_topdown(np.zeros((30, 40), dtype=np.int8), max_cells=1_000)
    assert load_topdown(path, max_cells=1_200).meta["map_shape"] == [30, 40]


def test_scene_info_of_a_mesh_20_km_across_exits_2_with_one_line(tmp_path, capsys):
    big = tmp_path / "big.glb"
    square_floor(20_000.0).export(big)
    assert main(["scene-info", str(big), "--up", "z"]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("falcon-data scene-info: error: ")
    assert "big.glb" in lines[0] and "cells" in lines[0] and "limit" in lines[0]
    assert "Traceback" not in captured.err

"""camera_rays.ray_chunks: the thread plan shared by the depth camera (rows) and the lidar (whole scans)."""

from __future__ import annotations

import numpy as np
import pytest

from falcon.sim.camera.camera_rays import ray_chunks


@pytest.mark.parametrize(("units_per_env", "rays_per_unit", "threads"), [(16, 16, 2), (1, 360, 2), (1, 360, 5), (8, 8, 64)])
def test_chunks_cover_every_ray_once_and_no_call_crosses_a_scene(units_per_env, rays_per_unit, threads):
    scene_index = np.array([0, 0, 2, 1, 1, 1, 0])
    cache = {}
    chunks = ray_chunks(scene_index, threads, units_per_env, rays_per_unit, cache)
    total_units = len(scene_index) * units_per_env
    assert len(chunks) == min(threads, total_units)
    assert [c[0] for c in chunks][0] == 0 and chunks[-1][1] == total_units
    rays = np.zeros(total_units * rays_per_unit, int)
    per_env = units_per_env * rays_per_unit
    for u0, u1, calls in chunks:
        assert calls[0][1] == u0 * rays_per_unit and calls[-1][2] == u1 * rays_per_unit
        for scene, a, b in calls:
            assert a < b and set(scene_index[np.arange(a, b) // per_env].tolist()) == {scene}
            rays[a:b] += 1
    assert (rays == 1).all()
    sizes = [u1 - u0 for u0, u1, _ in chunks]
    assert max(sizes) - min(sizes) <= 1  # balanced across the threads
    assert ray_chunks(scene_index, threads, units_per_env, rays_per_unit, cache) is chunks  # cached per assignment

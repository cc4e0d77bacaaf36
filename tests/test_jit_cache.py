"""A cold numba cache says, in one INFO line, that the simulator's kernels are compiling; a warm one says nothing."""

from __future__ import annotations

import logging
import os
import subprocess
import sys

import numba
import numpy as np
import pytest
from numba.core import event

from env_fixtures import episode, room_config, room_world
from falcon.sim import jit_cache
from falcon.sim.camera.camera_rays import fill_rays, pixel_coefficients
from falcon.sim.simulator import SocialNavSimulator

# The smallest kernel path: the embree renderer's construction compiles its three camera kernels (a few seconds).
RENDERER_SCRIPT = """
import logging
import trimesh
logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
from falcon.sim.camera.depth import DepthRenderer
from falcon.sim.jit_cache import announce_kernel_compilation
announce_kernel_compilation()
wall = trimesh.creation.box((0.2, 20, 5), trimesh.transformations.translation_matrix((3.1, 0, 0)))
DepthRenderer([wall], resolution=8, num_threads=1, backend="embree")
"""


def run_renderer(cache_dir) -> str:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache_dir)}
    done = subprocess.run([sys.executable, "-c", RENDERER_SCRIPT], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stderr


def test_a_cold_cache_announces_the_compile_once_and_a_warm_one_stays_silent(tmp_path):
    cold = run_renderer(tmp_path)
    assert cold.count(jit_cache.MESSAGE) == 1, cold
    assert list(tmp_path.rglob("*.nbi")), "the compiled kernels were not cached"
    warm = run_renderer(tmp_path)
    assert jit_cache.MESSAGE not in warm, warm


@pytest.fixture
def no_announcer(monkeypatch):
    """This process as if nothing had installed the announcement yet (earlier tests may have)."""
    old = jit_cache._listener
    if old is not None:
        event.unregister("numba:compile", old)
    monkeypatch.setattr(jit_cache, "_listener", None)
    yield
    if jit_cache._listener is not None:
        event.unregister("numba:compile", jit_cache._listener)
    if old is not None:
        event.register("numba:compile", old)


def test_the_simulator_installs_the_announcement(no_announcer, caplog):
    caplog.set_level(logging.INFO, logger="falcon.sim.jit_cache")
    world = room_world([episode((1.0, 1.0), (6.0, 4.0))])
    sim = SocialNavSimulator(world, room_config(renderer_backend="embree"))
    sim.renderer.close()
    assert jit_cache._listener is not None  # installed by the simulator (a cold cache has announced already)
    # A fresh, uncached copy of one of the package's kernels: numba compiles it, as on a cold cache.
    n = 8
    lateral, up = pixel_coefficients(n, 90.0)
    rays = np.empty((n * n, 3), np.float32)
    numba.njit(fill_rays.py_func)(rays, rays.copy(), np.empty(n * n, np.float32), 0, n, lateral, up,
                                  np.zeros((1, 3)), np.ones(1), np.zeros(1), 10.0)
    assert [r.getMessage() for r in caplog.records].count(jit_cache.MESSAGE) == 1

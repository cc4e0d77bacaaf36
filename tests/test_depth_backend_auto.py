"""``env.renderer_backend=auto`` (the default): gl where an EGL context opens, embree elsewhere, said once per process."""

from __future__ import annotations

import logging
import multiprocessing
import pickle

import numpy as np
import pytest
import trimesh

from env_fixtures import episode, room_config, room_world, tiny_config
from falcon.errors import FalconInputError
from falcon.sim.camera import depth, depth_gl
from falcon.sim.camera.depth import DepthRenderer
from falcon.sim.config import SimConfig
from falcon.sim.simulator import SocialNavSimulator

needs_gl = pytest.mark.skipif(not depth_gl.gl_available(), reason="moderngl with an EGL driver is not available")
EGL_MISSING = "libEGL.so.1: cannot open shared object file: No such file or directory"


@pytest.fixture
def fresh_probe():
    """Forget this process's probe and choice before and after the test (they are cached per process)."""
    depth_gl.gl_probe.cache_clear()
    depth.auto_backend.cache_clear()
    yield
    depth_gl.gl_probe.cache_clear()
    depth.auto_backend.cache_clear()


@pytest.fixture
def no_egl(monkeypatch, fresh_probe):
    """This process as on a machine without an EGL driver: creating the context fails as glcontext does."""
    try:
        import moderngl
    except ImportError:
        return  # no moderngl: the probe fails already

    def refuse(*args, **kwargs):
        raise Exception(EGL_MISSING)
    monkeypatch.setattr(moderngl, "create_standalone_context", refuse)


def choice_lines(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.getMessage().startswith("depth renderer:")]


def test_auto_is_the_default_and_accepted():
    assert SimConfig().renderer_backend == "auto"
    assert SimConfig(renderer_backend="auto").validate().renderer_backend == "auto"


@needs_gl
def test_auto_picks_gl_where_egl_opens_and_says_so_once_per_process(fresh_probe, caplog):
    caplog.set_level(logging.INFO, logger="falcon.sim.camera.depth")
    wall = trimesh.creation.box((0.2, 20, 5), trimesh.transformations.translation_matrix((3.1, 0, 0)))
    renderers = [DepthRenderer([wall], resolution=16, backend="auto") for _ in range(2)]
    assert [r.backend for r in renderers] == ["gl", "gl"]
    assert [r.requested_backend for r in renderers] == ["auto", "auto"]
    lines = choice_lines(caplog)
    assert len(lines) == 1 and lines[0].startswith("depth renderer: gl (moderngl ") and "EGL" in lines[0]
    img = renderers[0].render(np.array([0]), np.zeros((1, 3)), np.zeros(1), None, None)
    np.testing.assert_allclose(img[0, 8, 8], 0.3, atol=1e-5)  # the wall's face is 3 m ahead: 3 / 10
    for r in renderers:
        r.close()


def test_auto_falls_back_to_embree_without_egl_and_the_simulator_renders(no_egl, caplog):
    caplog.set_level(logging.INFO, logger="falcon.sim.camera.depth")
    world = room_world([episode((1.0, 1.0), (6.0, 4.0), yaw=0.3, humans=[((4.0, 2.0), (2.0, 2.0), (6.0, 2.0))])])
    auto = SocialNavSimulator(world, room_config(resolution=32), seed=1)  # the default backend: auto
    assert auto.cfg.renderer_backend == "auto" and auto.renderer.backend == "embree"
    lines = choice_lines(caplog)
    assert len(lines) == 1 and lines[0].startswith("depth renderer: embree (no ")
    assert EGL_MISSING in lines[0] or "no moderngl" in lines[0]
    embree = SocialNavSimulator(world, room_config(resolution=32, renderer_backend="embree"), seed=1)
    auto.reset()
    embree.reset()
    for action in (1, 2, 1, 3):
        auto.step(np.array([action]))
        embree.step(np.array([action]))
        np.testing.assert_array_equal(auto.depth, embree.depth)
    assert 0.0 < auto.depth.min() and (auto.depth < 1.0).mean() > 0.3  # floor and walls; no ceiling: sky reads 1
    assert len(choice_lines(caplog)) == 1  # the second simulator (explicit embree) says nothing
    auto.renderer.close()
    embree.renderer.close()


def test_explicit_gl_without_egl_is_one_clear_config_error(no_egl):
    with pytest.raises(FalconInputError) as info:
        SimConfig(renderer_backend="gl").validate()
    message = str(info.value)
    assert "\n" not in message and "field 'env.renderer_backend'" in message
    assert "auto" in message and "embree" in message and "pip install moderngl" in message
    assert "no EGL context" in message or "no moderngl" in message


@needs_gl
def test_the_default_backend_renders_the_same_frames_as_embree(tiny_data_dir, tiny_world):
    cfg = tiny_config(tiny_data_dir, num_envs=4, resolution=48)
    sims = [SocialNavSimulator(tiny_world, cfg, seed=5),
            SocialNavSimulator(tiny_world, tiny_config(tiny_data_dir, num_envs=4, resolution=48,
                                                       renderer_backend="embree"), seed=5)]
    assert [s.renderer.backend for s in sims] == ["gl", "embree"]
    rng = np.random.default_rng(0)
    for s in sims:
        s.reset()
    frames = [[s.depth.copy()] for s in sims]
    for _ in range(6):
        actions = rng.integers(1, 4, size=4)  # moves and turns only: every episode keeps running
        for s, f in zip(sims, frames):
            s.step(actions)
            f.append(s.depth.copy())
    gl, embree = np.stack(frames[0]), np.stack(frames[1])
    assert (embree < 1.0).mean() > 0.3
    diff = np.abs(gl - embree)
    assert (diff < 1e-4).mean() > 0.999  # as tests/test_depth.py: only pixels on triangle edges may differ
    for s in sims:
        s.renderer.close()


def _render_in_worker(blob: bytes) -> tuple[str, np.ndarray]:
    renderer = pickle.loads(blob)
    image = renderer.render(np.array([0, 0]), np.array([[0.0, 0.0, 0.0], [0.5, 0.2, 0.4]]), np.zeros(2),
                            np.array([[[2.0, 0.3]], [[9.0, 9.0]]]), None)
    backend = renderer.backend
    renderer.close()
    return backend, image


@needs_gl
def test_auto_chooses_again_and_renders_in_a_spawned_worker(fresh_probe):
    room = trimesh.util.concatenate([trimesh.creation.box((12.0, 10.0, 0.1)),
                                     trimesh.creation.box((0.3, 8.0, 3.0),
                                                          trimesh.transformations.translation_matrix((4.0, 0, 1.5)))])
    parent = DepthRenderer([room], resolution=32, backend="auto")
    blob = pickle.dumps(parent)
    expected = _render_in_worker(pickle.dumps(DepthRenderer([room], resolution=32, num_threads=1)))[1]
    with multiprocessing.get_context("spawn").Pool(1) as pool:  # collector=multiprocess spawns its workers
        backend, image = pool.apply(_render_in_worker, (blob,))
    parent.close()
    assert backend == "gl"
    assert (np.abs(image - expected) < 1e-4).mean() > 0.999 and (image < 1.0).mean() > 0.3

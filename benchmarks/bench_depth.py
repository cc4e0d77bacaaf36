"""Depth camera throughput against the raw embree ray-casting ceiling, measured in the same run.

For B = 16 cameras at navigable points of a procedural furnished home, 64², 128² and 256²:

- ceiling: the same camera rays (precomputed once) cast straight into one
  embreex scene (``EmbreeScene.run(..., query="DISTANCE")``), the batch split in
  two halves over 2 threads; nothing else (no ray building, no humans, no
  normalisation). This is what any embree-based env step can at best reach.
- render: ``DepthRenderer.render`` with 6 humans per camera, 2 threads, i.e.
  ray building + embree + exact cylinder compositing + normalisation.
- gl: the same call with ``backend="gl"`` (OpenGL rasterisation, Mesa llvmpipe
  through EGL on a CPU), when moderngl and EGL are available here.

All are timed alternately (one call of each, repeated) so
that load from other processes hits both alike; medians are quoted. Target
(issue 4): the whole env step must reach >= 80% of the ceiling, so the renderer
alone should be close to 100%.
"""

from __future__ import annotations

import math
import statistics
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from embreex import mesh_construction, rtcore_scene

from benchmarks.common import table
from falcon.sim.camera.camera_rays import pixel_coefficients
from falcon.sim.camera.depth import DepthRenderer
from falcon.sim.camera.depth_gl import gl_available
from falcon.sim.navigation.navgrid import build_navgrid
from falcon.sim.scenes.procedural import generate_scene

BATCH = 16
HUMANS = 6
THREADS = 2
RESOLUTIONS = (64, 128, 256)


def _room_and_poses(rng: np.random.Generator):
    """The procedural 'home' scene 0, B robot poses and B x 6 humans at navigable points."""
    scene = generate_scene("home", 0)
    grid = build_navgrid(scene.mesh)
    robots = grid.sample_navigable(rng, BATCH)
    poses = np.column_stack([robots, rng.uniform(-math.pi, math.pi, BATCH)])
    humans = grid.sample_navigable(rng, BATCH * HUMANS).reshape(BATCH, HUMANS, 2)
    return scene.mesh, grid.floor_z, poses, humans


def _camera_rays(poses: np.ndarray, floor_z: float, n: int, camera_height: float) -> tuple[np.ndarray, np.ndarray]:
    """The renderer's rays, built independently in numpy: (B * n * n, 3) origins and directions."""
    lateral, up = pixel_coefficients(n, 90.0)
    cos, sin = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    lat = np.tile(lateral, n)[None]
    dirs = np.empty((len(poses), n * n, 3), np.float32)
    dirs[..., 0] = cos[:, None] - sin[:, None] * lat
    dirs[..., 1] = sin[:, None] + cos[:, None] * lat
    dirs[..., 2] = np.repeat(up, n)[None]
    origins = np.empty_like(dirs)
    origins[..., 0] = poses[:, None, 0]
    origins[..., 1] = poses[:, None, 1]
    origins[..., 2] = floor_z + camera_height
    return origins.reshape(-1, 3), dirs.reshape(-1, 3)


def _interleaved_medians(fns, repeats: int, warmup: int = 2) -> list[float]:
    """Median seconds of each function, timed in alternation."""
    for fn in fns:
        for _ in range(warmup):
            fn()
    times = [[] for _ in fns]
    for _ in range(repeats):
        for k, fn in enumerate(fns):
            t0 = time.perf_counter()
            fn()
            times[k].append(time.perf_counter() - t0)
    return [statistics.median(t) for t in times]


def run(quick: bool) -> str:
    mesh, floor_z, poses, humans = _room_and_poses(np.random.default_rng(0))
    mask = np.ones((BATCH, HUMANS), bool)
    scene_index = np.zeros(BATCH, np.int64)
    floors = np.full(BATCH, floor_z)
    pool = ThreadPoolExecutor(THREADS)
    repeats = 5 if quick else 25
    with_gl = gl_available()

    rows = []
    for n in RESOLUTIONS:
        renderer = DepthRenderer([mesh], resolution=n, num_threads=THREADS)
        ceiling_scene = rtcore_scene.EmbreeScene(robust=renderer.robust)
        mesh_construction.TriangleMesh(ceiling_scene, np.ascontiguousarray(mesh.triangles, dtype=np.float32))
        origins, dirs = _camera_rays(poses, floor_z, n, renderer.camera_height)
        halves = np.array_split(np.arange(len(origins)), THREADS)
        parts = [(origins[h[0] : h[-1] + 1], dirs[h[0] : h[-1] + 1]) for h in halves]

        def ceiling() -> None:
            futures = [pool.submit(ceiling_scene.run, o, d, renderer.max_depth, "DISTANCE") for o, d in parts]
            for f in futures:
                f.result()

        def render() -> None:
            renderer.render(scene_index, poses, floors, humans, mask)

        def render_no_humans() -> None:
            renderer.render(scene_index, poses, floors, None, None)

        # The renderer must give the ceiling's image (humans aside): a check that the race is fair.
        plain = renderer.render(scene_index, poses, floors, None, None).reshape(-1)
        direct = np.minimum(ceiling_scene.run(origins, dirs, renderer.max_depth, "DISTANCE"), renderer.max_depth)
        assert np.allclose(plain, direct / renderer.max_depth, atol=1e-5), "renderer and ceiling rays disagree"

        fns = [ceiling, render, render_no_humans]
        if with_gl:
            gl_renderer = DepthRenderer([mesh], resolution=n, backend="gl")

            def render_gl() -> None:
                gl_renderer.render(scene_index, poses, floors, humans, mask)

            fns.append(render_gl)
        times = _interleaved_medians(fns, repeats)
        t_ceiling, t_render, t_plain = times[:3]
        row = [f"{n}²", f"{BATCH / t_ceiling:,.0f}", f"{BATCH / t_plain:,.0f}", f"{BATCH / t_render:,.0f}",
               f"{t_ceiling / t_render:.0%}"]
        if with_gl:
            row += [f"{BATCH / times[3]:,.0f}", f"{t_ceiling / times[3]:.0%}"]
            gl_renderer.close()
        rows.append(row)
        renderer.close()
    pool.shutdown()

    header = ["resolution", "ceiling: raw embree, img/s", "render, no humans, img/s",
              f"render, {HUMANS} humans, img/s", "render / ceiling"]
    if with_gl:
        header += [f"gl backend, {HUMANS} humans, img/s", "gl / ceiling"]
    gl_note = ("" if with_gl else
               " The GL backend (moderngl + EGL) is not available on this machine, so it is not measured.")
    return "\n".join([
        "## Depth camera (embree ray casting + cylinder humans)",
        "",
        f"B = {BATCH} cameras at navigable points of the procedural home, seed 0 ({len(mesh.faces)} triangles), {THREADS} threads, "
        f"medians of {repeats} alternating calls. Ceiling = the same rays cast straight into embree "
        "(no ray building, humans or normalisation). Target: the env step >= 80% of the ceiling, "
        "so the renderer alone close to 100%." + gl_note,
        "",
        table(header, rows),
    ])


if __name__ == "__main__":
    print(run(quick=True))

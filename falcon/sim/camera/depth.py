"""The robot's depth camera: ray casting (embree) of the static scene plus exact cylinder humans.

A level pinhole camera at ``floor_z + camera_height`` above the robot's position,
looking along its yaw, square image, row 0 at the top. Pixels hold the z-depth
along the optical axis (Habitat's depth sensor convention, not the ray length),
clipped to ``[0, max_depth]`` and divided by ``max_depth``; rays that hit nothing
within ``max_depth`` read 1.0.

How it is fast on a CPU (see ``benchmarks/bench_depth.py``):

- Camera-frame ray slopes are computed once per resolution; each call fills the
  world rays with one numba kernel (no Python loop over pixels or envs).
- Ray directions have a forward component of exactly 1, so embree's hit
  parameter *is* the z-depth, and the far clip ``tfar = max_depth`` makes misses
  read ``max_depth`` without a second pass.
- One embree scene per mesh; the rays of consecutive sub-environments that share
  a scene go to embree in one call (embree has no batched multi-scene call, so a
  short Python loop over scene runs is unavoidable).
- embreex and the numba kernels release the GIL, so the batch is split by image
  rows over a persistent thread pool (``num_threads``); the calling thread
  renders one share itself.
- Humans are composited analytically (:mod:`falcon.sim.camera.cylinders`), per column
  rather than per pixel, so six humans cost a few per cent of the ray casting.

``backend="gl"`` swaps the embree ray casting for OpenGL rasterisation of the
static scene (:mod:`falcon.sim.camera.depth_gl`, moderngl + EGL, optional); the humans
are composited by the same kernel, and a test checks the two images agree.
``backend="auto"`` (the env's default) takes gl where moderngl opens an EGL context
and embree elsewhere, probed and logged once per process (:func:`auto_backend`).

Embree's non-robust traversal is the default (``robust=False``): on four furnished
rooms x 100 random views at 128² it differed from the robust mode in 2 of 6.5
million pixels (rays grazing a shared edge) and is ~1.4x faster.
"""

from __future__ import annotations

import functools
import logging
import math
import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import trimesh
from embreex import mesh_construction, rtcore, rtcore_scene

from falcon.sim.camera.camera_rays import fill_rays, pixel_coefficients, ray_chunks
from falcon.sim.camera.cylinders import composite_rows, cylinder_columns
from falcon.sim.camera.depth_gl import gl_probe
from falcon.sim.config import RENDERER_BACKENDS as BACKENDS
from falcon.errors import FalconInputError

log = logging.getLogger(__name__)

_WHERE = "DepthRenderer"


def available_cores() -> int:
    """Cores this process may run on (the renderer's default thread count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


@functools.cache
def auto_backend() -> str:
    """The backend ``"auto"`` stands for in this process: gl when an EGL context opens, else embree.

    Probed once per process and logged once, at INFO, with the reason; never raises.
    """
    usable, why = gl_probe()
    chosen = "gl" if usable else "embree"
    log.info("depth renderer: %s (%s)", chosen, why)
    return chosen


class DepthRenderer:
    """Batched depth images of B robots, each in one of the given static scenes, with humans.

    Args:
        meshes: static scenes in the project frame (z up, metres); ``render`` picks one per
            sub-environment by ``scene_index``.
        resolution: image side in pixels (square image), >= 8.
        hfov_deg: horizontal (= vertical) field of view, degrees in (0, 180).
        camera_height: metres above the floor under the robot.
        max_depth: metres; depth is clipped here and divided by it.
        human_radius: metres, radius of the upright cylinder drawn for a human.
        human_height: metres, height of that cylinder above the floor.
        num_threads: ray-casting threads (None: every core this process may use; embree backend).
        robust: embree's robust traversal (slower; removes rare single-pixel cracks on edges).
        backend: ``"embree"`` (ray casting, pip-only, the default), ``"gl"`` (OpenGL
            rasterisation through EGL, :mod:`falcon.sim.camera.depth_gl`; needs moderngl and an EGL
            driver, checked here) or ``"auto"`` (gl where it runs, else embree: :func:`auto_backend`;
            chosen again in each process it is unpickled in). Both composite the humans with the
            same exact kernel.

    ``render`` is not re-entrant: one call at a time per renderer (its buffers are reused).

    >>> import trimesh
    >>> wall = trimesh.creation.box((0.2, 20, 5), trimesh.transformations.translation_matrix((3.1, 0, 0)))
    >>> r = DepthRenderer([wall], resolution=16, num_threads=1)
    >>> img = r.render(np.array([0]), np.array([[0.0, 0.0, 0.0]]), np.zeros(1), None, None)
    >>> round(float(img[0, 8, 8]), 4)  # the wall's face is 3 m ahead: 3 / 10
    0.3
    """

    def __init__(
        self,
        meshes: Sequence[trimesh.Trimesh],
        resolution: int = 128,
        hfov_deg: float = 90.0,
        camera_height: float = 1.25,
        max_depth: float = 10.0,
        human_radius: float = 0.3,
        human_height: float = 1.7,
        num_threads: int | None = None,
        robust: bool = False,
        backend: str = "embree",
    ):
        _check_config(meshes, resolution, hfov_deg, camera_height, max_depth, human_radius, human_height, num_threads)
        if backend not in BACKENDS:
            raise FalconInputError(f"invalid value {backend!r}; accepted: {' | '.join(BACKENDS)}", path=_WHERE,
                                   field="backend")
        self.requested_backend = backend
        self.backend = auto_backend() if backend == "auto" else backend
        self.resolution = int(resolution)
        self.hfov_deg = float(hfov_deg)
        self.camera_height = float(camera_height)
        self.max_depth = float(max_depth)
        self.human_radius = float(human_radius)
        self.human_height = float(human_height)
        self.num_threads = int(num_threads) if num_threads is not None else available_cores()
        self.robust = bool(robust)
        # Only the triangles are kept: enough to rebuild the embree scenes after unpickling.
        self._triangles = [np.ascontiguousarray(m.triangles, dtype=np.float32) for m in meshes]
        self._setup()

    @property
    def num_scenes(self) -> int:
        return len(self._triangles)

    # -- construction ---------------------------------------------------------------

    def _setup(self) -> None:
        """Build the embree scenes (or GL buffers), the camera coefficients, the thread pool; warm the kernels."""
        self._lateral, self._up = pixel_coefficients(self.resolution, self.hfov_deg)
        self._buffers: dict[tuple[int, int], dict[str, np.ndarray]] = {}
        self._plans: dict[bytes, list] = {}  # scene_index bytes -> thread chunks (camera_rays.ray_chunks)
        self._pool = None
        self._scenes = []
        self._gl = None
        if self.backend == "gl":
            from falcon.sim.camera.depth_gl import GLDepthRasteriser

            self._gl = GLDepthRasteriser(self._triangles, self.resolution, self.hfov_deg, self.max_depth)
            self._warm_up()
            return
        self._device = rtcore.EmbreeDevice()
        probe_o = np.zeros((1, 3), np.float32)
        probe_d = np.array([[1.0, 0.0, 0.0]], np.float32)
        for tris in self._triangles:
            scene = rtcore_scene.EmbreeScene(self._device, robust=self.robust)
            mesh_construction.TriangleMesh(scene, tris)
            scene.run(probe_o, probe_d, query="DISTANCE")  # commits the BVH now, not in the hot path
            self._scenes.append(scene)
        self._pool = ThreadPoolExecutor(self.num_threads - 1, thread_name_prefix="depth") if self.num_threads > 1 else None
        self._warm_up()
        log.debug("depth renderer: %d scenes, %d^2 px, %d threads", len(self._scenes), self.resolution, self.num_threads)

    def _warm_up(self) -> None:
        """Compile (or load from numba's cache) the kernels at construction instead of at the first step."""
        self.render(np.zeros(1, np.int64), np.zeros((1, 3)), np.zeros(1), np.zeros((1, 1, 2)), np.ones((1, 1), bool))

    def close(self) -> None:
        """Stop the worker threads and free the GL context (idempotent)."""
        if getattr(self, "_pool", None) is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        if getattr(self, "_gl", None) is not None:
            self._gl.release()
            self._gl = None

    def __enter__(self) -> DepthRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        pool = getattr(self, "_pool", None)
        if pool is not None:
            pool.shutdown(wait=False)

    def __getstate__(self) -> dict:
        # Embree scenes and threads cannot be pickled (multi-process envs); rebuilt on load.
        state = self.__dict__.copy()
        for key in ("_device", "_scenes", "_pool", "_buffers", "_plans", "_gl"):
            state.pop(key, None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        if self.requested_backend == "auto":  # another process may lack EGL (a Ray worker on another machine)
            self.backend = auto_backend()
        self._setup()

    # -- rendering --------------------------------------------------------------------

    def render(
        self,
        scene_index: np.ndarray,
        poses: np.ndarray,
        floor_z: np.ndarray,
        humans: np.ndarray | None,
        human_mask: np.ndarray | None,
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """Depth images of B cameras.

        Args:
            scene_index: (B,) int, index into the constructor's ``meshes`` per sub-environment.
            poses: (B, 3) world-frame robot pose ``[x, y, yaw]`` (metres, radians CCW from +x).
            floor_z: (B,) floor height under each robot (metres); the camera sits
                ``camera_height`` above it and the humans stand on it.
            humans: (B, M, 2) world xy of the humans' axes, or None for no humans.
            human_mask: (B, M) bool, True where a human exists (None: all of ``humans``).
            out: optional (B, res, res) float32 C-contiguous array to write into.

        Returns:
            (B, res, res) float32 in [0, 1]: z-depth / max_depth, 1.0 where nothing is hit.
        """
        scene_index, poses, floor_z, humans, human_mask = self._check_inputs(scene_index, poses, floor_z, humans, human_mask)
        n_env, n_human = humans.shape[:2]
        n = self.resolution
        if out is None:
            out = np.empty((n_env, n, n), np.float32)
        elif out.shape != (n_env, n, n) or out.dtype != np.float32 or not out.flags.c_contiguous:
            raise FalconInputError(
                f"shape {out.shape} dtype {out.dtype}; accepted: a C-contiguous float32 array of shape {(n_env, n, n)}",
                path=_WHERE,
                field="out",
            )
        buf = self._buffers_for(n_env, n_human)
        cam = buf["cam"]
        cam[:, 0] = poses[:, 0]
        cam[:, 1] = poses[:, 1]
        cam[:, 2] = floor_z + self.camera_height
        cos_yaw = np.cos(poses[:, 2])
        sin_yaw = np.sin(poses[:, 2])
        cylinder_columns(
            cam, cos_yaw, sin_yaw, self._lateral, humans, human_mask, self.human_radius,
            buf["t_in"], buf["t_out"], buf["col_lo"], buf["col_hi"],
        )
        rows = out.reshape(n_env * n, n)
        if self._gl is not None:
            self._gl.render(buf["tfar"], scene_index, cam, cos_yaw, sin_yaw)
            composite_rows(rows, buf["tfar"], 0, n_env * n, self._up, cam, floor_z, self.human_height,
                           buf["t_in"], buf["t_out"], buf["col_lo"], buf["col_hi"], self.max_depth)
            return out
        chunks = ray_chunks(scene_index[:n_env], self.num_threads, self.resolution, self.resolution, self._plans)

        def work(chunk: tuple[int, int, list[tuple[int, int, int]]]) -> None:
            row0, row1, calls = chunk
            fill_rays(buf["origins"], buf["directions"], buf["tfar"], row0, row1,
                      self._lateral, self._up, cam, cos_yaw, sin_yaw, self.max_depth)
            for scene, ray0, ray1 in calls:
                tfar = buf["tfar"][ray0:ray1]
                hit = self._scenes[scene].run(
                    buf["origins"][ray0:ray1], buf["directions"][ray0:ray1], dists=tfar, query="DISTANCE",
                )
                if hit is not tfar:  # embreex 4.4 writes into `dists` in place; copy if a version does not
                    tfar[:] = hit
            composite_rows(rows, buf["tfar"], row0, row1, self._up, cam, floor_z, self.human_height,
                           buf["t_in"], buf["t_out"], buf["col_lo"], buf["col_hi"], self.max_depth)

        if self._pool is None or len(chunks) == 1:
            for chunk in chunks:
                work(chunk)
        else:
            futures = [self._pool.submit(work, chunk) for chunk in chunks[1:]]
            work(chunks[0])
            for f in futures:
                f.result()
        return out

    def _buffers_for(self, n_env: int, n_human: int) -> dict[str, np.ndarray]:
        """Reusable work arrays for a batch shape (allocated once per shape)."""
        key = (n_env, n_human)
        buf = self._buffers.get(key)
        if buf is None:
            n = self.resolution
            rays = n_env * n * n
            buf = {
                "origins": np.empty((rays, 3), np.float32),
                "directions": np.empty((rays, 3), np.float32),
                "tfar": np.empty(rays, np.float32),
                "cam": np.empty((n_env, 3), np.float64),
                "t_in": np.empty((n_env, n_human, n), np.float64),
                "t_out": np.empty((n_env, n_human, n), np.float64),
                "col_lo": np.empty((n_env, n_human), np.int64),
                "col_hi": np.empty((n_env, n_human), np.int64),
            }
            self._buffers[key] = buf
        return buf

    def _check_inputs(self, scene_index, poses, floor_z, humans, human_mask):
        """Arrays of the kernels' dtypes and shapes, or one clear error naming the argument."""
        scene_index = np.asarray(scene_index)
        if scene_index.ndim != 1 or scene_index.dtype.kind not in "iu":
            raise FalconInputError(f"shape {scene_index.shape} dtype {scene_index.dtype}; accepted: (B,) integers",
                                   path=_WHERE, field="scene_index")
        n_env = scene_index.shape[0]
        if n_env == 0:
            raise FalconInputError("empty batch; accepted: B >= 1", path=_WHERE, field="scene_index")
        lo, hi = int(scene_index.min()), int(scene_index.max())
        if lo < 0 or hi >= len(self._triangles):
            raise FalconInputError(f"values in [{lo}, {hi}]; accepted: [0, {len(self._triangles) - 1}] (one per mesh)",
                                   path=_WHERE, field="scene_index")
        scene_index = scene_index.astype(np.int64, copy=False)
        poses = np.ascontiguousarray(poses, dtype=np.float64)
        if poses.shape != (n_env, 3) or not np.isfinite(poses).all():
            raise FalconInputError(f"shape {poses.shape}; accepted: finite (B={n_env}, 3) [x, y, yaw]",
                                   path=_WHERE, field="poses")
        floor_z = np.ascontiguousarray(floor_z, dtype=np.float64)
        if floor_z.shape != (n_env,) or not np.isfinite(floor_z).all():
            raise FalconInputError(f"shape {floor_z.shape}; accepted: finite (B={n_env},)", path=_WHERE, field="floor_z")
        if humans is None:
            humans = np.zeros((n_env, 0, 2))
        humans = np.ascontiguousarray(humans, dtype=np.float64)
        if humans.ndim != 3 or humans.shape[0] != n_env or humans.shape[2] != 2:
            raise FalconInputError(f"shape {humans.shape}; accepted: (B={n_env}, M, 2) world xy",
                                   path=_WHERE, field="humans")
        if human_mask is None:
            human_mask = np.ones(humans.shape[:2], bool)
        human_mask = np.ascontiguousarray(human_mask, dtype=bool)
        if human_mask.shape != humans.shape[:2]:
            raise FalconInputError(f"shape {human_mask.shape}; accepted: {humans.shape[:2]} bool like humans",
                                   path=_WHERE, field="human_mask")
        human_mask = human_mask & np.isfinite(humans).all(axis=2)
        return scene_index, poses, floor_z, humans, human_mask


def _check_config(meshes, resolution, hfov_deg, camera_height, max_depth, human_radius, human_height, num_threads) -> None:
    """One clear FalconInputError for an impossible camera or scene list, at construction."""

    def bad(field: str, value: object, accepted: str) -> FalconInputError:
        return FalconInputError(f"invalid value {value!r}; accepted: {accepted}", path=_WHERE, field=field)

    if isinstance(meshes, trimesh.Trimesh) or not isinstance(meshes, Sequence) or len(meshes) == 0:
        raise bad("meshes", type(meshes).__name__, "a non-empty list of trimesh.Trimesh")
    for i, mesh in enumerate(meshes):
        if not isinstance(mesh, trimesh.Trimesh):
            raise bad(f"meshes[{i}]", type(mesh).__name__, "a trimesh.Trimesh (load with force='mesh')")
        if len(mesh.faces) == 0 or not np.isfinite(mesh.vertices).all():
            raise bad(f"meshes[{i}]", f"{len(mesh.faces)} faces", "a mesh with >= 1 face and finite vertices")
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)) or resolution < 8:
        raise bad("resolution", resolution, "an integer >= 8 (pixels)")
    if not _is_number(hfov_deg) or not 0.0 < hfov_deg < 180.0:
        raise bad("hfov_deg", hfov_deg, "degrees in (0, 180)")
    for field, value in (("camera_height", camera_height), ("max_depth", max_depth),
                         ("human_radius", human_radius), ("human_height", human_height)):
        if not _is_number(value) or not 0.0 < value < math.inf:
            raise bad(field, value, "finite metres > 0")
    if num_threads is not None and (isinstance(num_threads, bool) or not isinstance(num_threads, (int, np.integer))
                                    or num_threads < 1):
        raise bad("num_threads", num_threads, "None (all cores) or an integer >= 1")


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool) and math.isfinite(value)

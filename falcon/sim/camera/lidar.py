"""The robot's planar lidar: a horizontal fan of rays cast with the depth renderer's embree scenes, plus cylinder humans.

N beams evenly over 360° in the horizontal plane ``height`` above the floor under
the robot; beam ``k`` points ``2πk/N`` rad counter-clockwise from the robot's
heading (beam 0 straight ahead, beam N/4 to its left). A reading is the range
(ray length, metres) to the first surface, clipped to ``max_range`` and divided
by it, so beams that hit nothing within ``max_range`` read 1.0: the depth
camera's normalisation (:mod:`falcon.sim.camera.depth`), of ray length instead
of z-depth since a scan has no optical axis.

The default height, 0.2 m (``env.lidar_height``), lies under the top of the
lowest furniture of the built-in scenes (0.25 m ottomans; every box stands on the
floor) and above the 0.1 m the navigation grid ignores, so the scan sees every
obstacle the robot can bump into there, and it cuts the humans' legs (the
depth camera's upright cylinders, same radius and height, standing on the
floor). Table tops on legs in mesh scenes show only their legs, as to a real
scanner.

Noise (``noise_std`` metres, default 0): Gaussian, added to every return (a beam
that hit within range) before clipping to ``[0, max_range]``; misses stay
exactly 1.0, as a real scanner reports no return rather than a noisy maximum. It
is drawn from the generator passed to :meth:`LidarScanner.scan` (the
simulator's, seeded with the env), in the calling thread, so seeded runs repeat.

Ray casting is the depth renderer's, not a second one: the scanner holds a
:class:`~falcon.sim.camera.depth.DepthRenderer` with the embree backend (the
env's depth camera when that casts with embree, else a ray-casting one of its
own) and uses its embree scenes (one BVH per mesh, built once), its persistent
thread pool and its input checks. The batch's sub-environments are split into
one chunk per thread; in a chunk the rays of consecutive sub-environments that
share a scene go to embree in one call; the numba kernels and embree release
the GIL.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numba
import numpy as np
import trimesh

from falcon.errors import FalconInputError
from falcon.sim.camera.camera_rays import ray_chunks
from falcon.sim.camera.depth import DepthRenderer

_WHERE = "LidarScanner"
_CASTER_RESOLUTION = 8  # pixels: the smallest image of a scanner's own renderer (only its scenes and threads are used)


class LidarScanner:
    """Batched planar scans of B robots, each in one of the given static scenes, with humans.

    Args:
        meshes: static scenes in the project frame (z up, metres); ``scan`` picks one per
            sub-environment by ``scene_index``. Ignored for the rays when ``share`` casts with embree
            (its scenes are these meshes' already).
        beams: N, beams evenly over 360°, >= 1.
        max_range: metres; ranges are clipped here and divided by it.
        height: metres above the floor under the robot of the scan plane.
        noise_std: metres, std of the Gaussian noise on each return (0: exact readings).
        num_threads: ray-casting threads of a renderer of its own (None: every core); a shared
            renderer keeps its own.
        robust: embree's robust traversal, for a renderer of its own.
        share: the env's depth renderer: its embree scenes and threads are used when its backend is
            embree, and its humans' cylinder radius and height always.

    ``scan`` is not re-entrant, nor to be called while the shared renderer renders (one thread pool).

    >>> import trimesh
    >>> wall = trimesh.creation.box((0.2, 20, 5), trimesh.transformations.translation_matrix((3.1, 0, 0)))
    >>> lidar = LidarScanner([wall], beams=4, num_threads=1)
    >>> scan = lidar.scan(np.array([0]), np.array([[0.0, 0.0, 0.0]]), np.zeros(1), None, None)
    >>> [round(float(v), 4) for v in scan[0]]  # ahead the wall's face at 3 m (3 / 10); left, behind, right: nothing
    [0.3, 1.0, 1.0, 1.0]
    """

    def __init__(
        self,
        meshes: Sequence[trimesh.Trimesh],
        beams: int = 360,
        max_range: float = 10.0,
        height: float = 0.2,
        noise_std: float = 0.0,
        num_threads: int | None = None,
        robust: bool = False,
        share: DepthRenderer | None = None,
    ):
        _check_config(beams, max_range, height, noise_std)
        self.beams = int(beams)
        self.max_range = float(max_range)
        self.height = float(height)
        self.noise_std = float(noise_std)
        self._owns_caster = share is None or share.backend != "embree"
        if not self._owns_caster:
            if share.num_scenes != len(meshes):
                raise FalconInputError(f"{share.num_scenes} scenes in the shared renderer, {len(meshes)} meshes given; "
                                       "accepted: the renderer of these meshes", path=_WHERE, field="share")
            self._caster = share
        else:
            humans = {} if share is None else {"human_radius": share.human_radius, "human_height": share.human_height}
            self._caster = DepthRenderer(meshes, resolution=_CASTER_RESOLUTION, num_threads=num_threads, robust=robust,
                                         backend="embree", **humans)
        angles = 2.0 * np.pi * np.arange(self.beams) / self.beams
        self._cos_beam, self._sin_beam = np.cos(angles), np.sin(angles)
        self._buffers: dict[tuple[int, int], dict[str, np.ndarray]] = {}
        self._plans: dict[bytes, list] = {}
        # compile (or load from numba's cache) the kernels now, not at the first step
        self.scan(np.zeros(1, np.int64), np.zeros((1, 3)), np.zeros(1), np.zeros((1, 1, 2)), np.ones((1, 1), bool),
                  rng=np.random.default_rng(0))

    @property
    def human_radius(self) -> float:
        return self._caster.human_radius

    @property
    def human_height(self) -> float:
        return self._caster.human_height

    def close(self) -> None:
        """Stop a renderer of its own's worker threads (a shared one is closed by its owner); idempotent."""
        if self._owns_caster:
            self._caster.close()

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state.pop("_buffers", None)
        state.pop("_plans", None)
        return state  # the renderer pickles itself (and is rebuilt on load; a shared one once)

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._buffers, self._plans = {}, {}

    # -- scanning ----------------------------------------------------------------------

    def scan(
        self,
        scene_index: np.ndarray,
        poses: np.ndarray,
        floor_z: np.ndarray,
        humans: np.ndarray | None,
        human_mask: np.ndarray | None,
        rng: np.random.Generator | None = None,
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """Planar scans of B robots.

        Args:
            scene_index, poses, floor_z, humans, human_mask: as :meth:`DepthRenderer.render`.
            rng: the generator of the noise; needed when ``noise_std > 0``.
            out: optional (B, N) float32 C-contiguous array to write into.

        Returns:
            (B, N) float32 in [0, 1]: range / max_range, 1.0 where nothing is hit within range.
        """
        caster = self._caster  # (its private parts are this sub-package's shared ray-casting machinery)
        scene_index, poses, floor_z, humans, human_mask = caster._check_inputs(scene_index, poses, floor_z, humans,
                                                                             human_mask)
        n_env, n_human = humans.shape[:2]
        n = self.beams
        if out is None:
            out = np.empty((n_env, n), np.float32)
        elif out.shape != (n_env, n) or out.dtype != np.float32 or not out.flags.c_contiguous:
            raise FalconInputError(f"shape {out.shape} dtype {out.dtype}; accepted: a C-contiguous float32 array of "
                                   f"shape {(n_env, n)}", path=_WHERE, field="out")
        if self.noise_std > 0 and rng is None:
            raise FalconInputError(f"noise_std is {self.noise_std} m but no generator was given; accepted: a "
                                   "numpy Generator", path=_WHERE, field="rng")
        buf = self._buffers_for(n_env, n_human)
        cam = buf["cam"]
        cam[:, 0] = poses[:, 0]
        cam[:, 1] = poses[:, 1]
        cam[:, 2] = floor_z + self.height
        cos_yaw = np.cos(poses[:, 2])
        sin_yaw = np.sin(poses[:, 2])
        # the humans stand on the floor under the robot: the scan plane cuts them when it is below their tops
        humans_cut = self.height <= caster.human_height

        def work(chunk: tuple[int, int, list[tuple[int, int, int]]]) -> None:
            env0, env1, calls = chunk
            fill_fan(buf["origins"], buf["directions"], buf["tfar"], env0, env1, self._cos_beam, self._sin_beam,
                     cam, cos_yaw, sin_yaw, self.max_range)
            for scene, ray0, ray1 in calls:
                tfar = buf["tfar"][ray0:ray1]
                hit = caster._scenes[scene].run(buf["origins"][ray0:ray1], buf["directions"][ray0:ray1], dists=tfar,
                                                query="DISTANCE")
                if hit is not tfar:  # embreex 4.4 writes into `dists` in place; copy if a version does not
                    tfar[:] = hit
            if humans_cut:
                cylinder_ranges(buf["tfar"], env0, env1, self._cos_beam, self._sin_beam, cam, cos_yaw, sin_yaw,
                                humans, human_mask, caster.human_radius)

        chunks = ray_chunks(scene_index[:n_env], self._caster.num_threads, 1, self.beams, self._plans)
        pool = caster._pool
        if pool is None or len(chunks) == 1:
            for chunk in chunks:
                work(chunk)
        else:
            futures = [pool.submit(work, chunk) for chunk in chunks[1:]]
            work(chunks[0])
            for f in futures:
                f.result()
        ranges = buf["tfar"].reshape(n_env, n)
        far = np.float32(self.max_range)  # what a miss reads (embree's far clip), exactly
        if self.noise_std > 0:
            hit = ranges < far
            noisy = np.clip(ranges + rng.normal(0.0, self.noise_std, ranges.shape), 0.0, self.max_range)
            np.divide(np.where(hit, noisy, self.max_range), self.max_range, out=out, casting="same_kind")
        else:
            np.divide(ranges, far, out=out)
        np.minimum(out, np.float32(1.0), out=out)
        return out

    def _buffers_for(self, n_env: int, n_human: int) -> dict[str, np.ndarray]:
        """Reusable work arrays for a batch shape (allocated once per shape)."""
        key = (n_env, n_human)
        buf = self._buffers.get(key)
        if buf is None:
            rays = n_env * self.beams
            buf = {
                "origins": np.empty((rays, 3), np.float32),
                "directions": np.empty((rays, 3), np.float32),
                "tfar": np.empty(rays, np.float32),
                "cam": np.empty((n_env, 3), np.float64),
            }
            self._buffers[key] = buf
        return buf


@numba.njit(cache=True, nogil=True)
def fill_fan(
    origins: np.ndarray,  # (B * N, 3) float32, written
    directions: np.ndarray,  # (B * N, 3) float32, written: unit horizontal beam directions
    tfar: np.ndarray,  # (B * N,) float32, written: max_range (embree's far clip)
    env0: int,  # first sub-environment to fill
    env1: int,  # one past the last
    cos_beam: np.ndarray,  # (N,) float64 beam angles in the robot frame
    sin_beam: np.ndarray,  # (N,) float64
    cam: np.ndarray,  # (B, 3) float64 world position of the scan centre
    cos_yaw: np.ndarray,  # (B,) float64
    sin_yaw: np.ndarray,  # (B,) float64
    max_range: float,  # metres
) -> None:
    """Write the world-frame beams of sub-environments ``env0 .. env1``; unit directions, so embree's ``t`` is the range."""
    n = cos_beam.shape[0]
    far = np.float32(max_range)
    for b in range(env0, env1):
        ox = np.float32(cam[b, 0])
        oy = np.float32(cam[b, 1])
        oz = np.float32(cam[b, 2])
        for k in range(n):
            i = b * n + k
            directions[i, 0] = cos_yaw[b] * cos_beam[k] - sin_yaw[b] * sin_beam[k]
            directions[i, 1] = sin_yaw[b] * cos_beam[k] + cos_yaw[b] * sin_beam[k]
            directions[i, 2] = 0.0
            origins[i, 0] = ox
            origins[i, 1] = oy
            origins[i, 2] = oz
            tfar[i] = far


@numba.njit(cache=True, nogil=True)
def cylinder_ranges(
    tfar: np.ndarray,  # (B * N,) float32 static-scene ranges, lowered in place to the nearer human
    env0: int,  # first sub-environment to composite
    env1: int,  # one past the last
    cos_beam: np.ndarray,  # (N,) float64
    sin_beam: np.ndarray,  # (N,) float64
    cam: np.ndarray,  # (B, 3) float64 scan centre
    cos_yaw: np.ndarray,  # (B,) float64
    sin_yaw: np.ndarray,  # (B,) float64
    centres: np.ndarray,  # (B, M, 2) float64 world xy of each human's axis
    mask: np.ndarray,  # (B, M) bool, True where the human exists
    radius: float,  # metres
) -> None:
    """Each beam's first hit of the humans' circles (the scan plane's cut of the cylinders), where nearer.

    With the beam ``w + t d`` (``w`` the centre minus the axis, ``|d| = 1``), ``|w + t d| = r`` gives
    ``t = -w.d -+ sqrt((w.d)^2 - |w|^2 + r^2)``; the first surface at ``t > 0`` is the entry, or the
    exit when the scanner is inside the circle (as :mod:`falcon.sim.camera.cylinders`).
    """
    n = cos_beam.shape[0]
    n_human = mask.shape[1]
    r2 = radius * radius
    for b in range(env0, env1):
        for m in range(n_human):
            if not mask[b, m]:
                continue
            wx = cam[b, 0] - centres[b, m, 0]
            wy = cam[b, 1] - centres[b, m, 1]
            cc = wx * wx + wy * wy - r2
            for k in range(n):
                dx = cos_yaw[b] * cos_beam[k] - sin_yaw[b] * sin_beam[k]
                dy = sin_yaw[b] * cos_beam[k] + cos_yaw[b] * sin_beam[k]
                half_b = wx * dx + wy * dy
                disc = half_b * half_b - cc
                if disc < 0.0:
                    continue
                sq = math.sqrt(disc)
                t = -half_b - sq
                if t <= 0.0:
                    t = -half_b + sq
                if t > 0.0 and t < tfar[b * n + k]:
                    tfar[b * n + k] = t


def _check_config(beams, max_range, height, noise_std) -> None:
    """One clear FalconInputError for an impossible scanner, at construction."""

    def bad(field: str, value: object, accepted: str) -> FalconInputError:
        return FalconInputError(f"invalid value {value!r}; accepted: {accepted}", path=_WHERE, field=field)

    if isinstance(beams, bool) or not isinstance(beams, (int, np.integer)) or beams < 1:
        raise bad("beams", beams, "an integer >= 1")
    for field, value, low_open in (("max_range", max_range, True), ("height", height, True),
                                   ("noise_std", noise_std, False)):
        number = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
        if not number or not math.isfinite(value) or value < 0 or (low_open and value == 0):
            raise bad(field, value, "finite metres " + ("> 0" if low_open else ">= 0"))

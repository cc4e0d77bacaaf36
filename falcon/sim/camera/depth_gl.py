"""Static-scene z-depth by OpenGL rasterisation (moderngl, headless EGL): the renderer's fast backend.

The B camera views are tiled into one float framebuffer and drawn with one call
per view (GL has no multi-scene batched draw, so a short Python loop over the
views is unavoidable); the fragment shader writes the linear z-depth
``dot(p - camera, forward)``, which is affine in the triangle and hence exactly
interpolated. Pixel centres are sampled as in the ray caster, so the image
matches embree's up to triangle-edge rasterisation rules and a 1 cm near plane.
Humans are then composited exactly by the same cylinder kernel as the embree
path (:mod:`falcon.sim.camera.cylinders`), so they agree bit for bit.

Needs ``pip install moderngl`` and an EGL driver (Debian: ``libegl1
libegl-mesa0 libgl1-mesa-dri``; Mesa's llvmpipe runs it on the CPU, a GPU
driver runs the same code on the GPU). :func:`open_gl_context` says clearly
what is missing; :func:`gl_probe` tells ``backend="auto"`` whether GL runs here,
once per process.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from falcon.errors import FalconInputError

NEAR_PLANE = 0.01  # metres; as Habitat's depth sensor. Geometry nearer than this is not drawn.

_VERTEX = """
#version 330
uniform mat4 u_mvp;
uniform vec3 u_cam;
uniform vec3 u_fwd;
in vec3 in_pos;
out float v_depth;
void main() {
    gl_Position = u_mvp * vec4(in_pos, 1.0);
    v_depth = dot(in_pos - u_cam, u_fwd);
}
"""

_FRAGMENT = """
#version 330
in float v_depth;
out float f_depth;
void main() {
    f_depth = v_depth;
}
"""

#: what the GL backend needs installed, for the errors that name it
GL_NEEDS = "`pip install moderngl` and an EGL driver (Debian/Ubuntu: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri)"
_INSTALL_HINT = ("accepted: backend='embree' (no extra packages) or 'auto' (gl where it runs, else embree), "
                 f"or install the GL backend's needs: {GL_NEEDS}")


def _try_gl_context():
    """``(context, None)``, or ``(None, why)`` with a short reason (the missing package or EGL's error)."""
    try:
        import moderngl
    except ImportError as err:
        return None, f"no moderngl: {err}"
    try:
        return moderngl.create_standalone_context(backend="egl", require=330), None
    except Exception as err:  # moderngl/glcontext raise plain Exceptions for a missing libEGL or driver
        return None, f"no EGL context: {err}"


def open_gl_context():
    """A headless moderngl context on EGL, or one FalconInputError saying what is missing."""
    ctx, why = _try_gl_context()
    if ctx is None:
        raise FalconInputError(f"backend 'gl' cannot run here ({why}); {_INSTALL_HINT}",
                               path="DepthRenderer", field="backend")
    return ctx


@functools.cache
def gl_probe() -> tuple[bool, str]:
    """``(usable, why)`` for the GL backend in this process, probed once (an EGL context costs ~80 ms)."""
    ctx, why = _try_gl_context()
    if ctx is None:
        return False, why
    import moderngl  # importable: the context opened

    renderer = ctx.info.get("GL_RENDERER", "unknown GL renderer")
    ctx.release()
    return True, f"moderngl {moderngl.__version__}, EGL, {renderer}"


def gl_available() -> bool:
    """Whether the GL backend can run here (moderngl importable and an EGL context opens; cached)."""
    return gl_probe()[0]


class GLDepthRasteriser:
    """Z-depth of the static scenes for a batch of level pinhole cameras, by rasterisation.

    Args:
        triangles: per scene, (T, 3, 3) float32 triangle corners in the project frame.
        resolution: image side, pixels.
        hfov_deg: horizontal (= vertical) field of view, degrees.
        max_depth: metres; the far plane, and the value of pixels that see nothing.
    """

    def __init__(self, triangles: list[np.ndarray], resolution: int, hfov_deg: float, max_depth: float):
        self.ctx = open_gl_context()
        import moderngl  # importable: open_gl_context checked it

        self._moderngl = moderngl
        self.resolution = resolution
        self.max_depth = max_depth
        self._focal = 1.0 / math.tan(math.radians(hfov_deg) / 2.0)
        self._program = self.ctx.program(vertex_shader=_VERTEX, fragment_shader=_FRAGMENT)
        self._vaos = []
        for tris in triangles:
            vbo = self.ctx.buffer(np.ascontiguousarray(tris, dtype=np.float32).tobytes())
            self._vaos.append(self.ctx.vertex_array(self._program, [(vbo, "3f", "in_pos")]))
        self._targets: dict[int, tuple] = {}

    def release(self) -> None:
        """Free the GL objects and the context."""
        if self.ctx is not None:
            self.ctx.release()
            self.ctx = None

    def _target(self, n_env: int):
        """A framebuffer tiling ``n_env`` views (cols x rows), reused per batch size."""
        target = self._targets.get(n_env)
        if target is None:
            n = self.resolution
            cols = math.ceil(math.sqrt(n_env))
            rows = math.ceil(n_env / cols)
            size = (cols * n, rows * n)
            fbo = self.ctx.framebuffer(
                color_attachments=[self.ctx.renderbuffer(size, components=1, dtype="f4")],
                depth_attachment=self.ctx.depth_renderbuffer(size),
            )
            readback = np.empty((rows, n, cols, n), np.float32)
            target = (fbo, cols, rows, readback)
            self._targets[n_env] = target
        return target

    def render(self, out: np.ndarray, scene_index: np.ndarray, cam: np.ndarray,
               cos_yaw: np.ndarray, sin_yaw: np.ndarray) -> None:
        """Write (B * n * n,) float32 z-depth in metres (max_depth where nothing is hit) into ``out``.

        ``out`` is in image order: env, row (0 = top), column.
        """
        n = self.resolution
        n_env = len(scene_index)
        fbo, cols, rows, readback = self._target(n_env)
        mvps = self._view_projections(cam, cos_yaw, sin_yaw)
        ctx = self.ctx
        fbo.use()
        ctx.enable(self._moderngl.DEPTH_TEST)
        ctx.disable(self._moderngl.CULL_FACE)  # embree hits back faces too
        fbo.viewport = (0, 0) + fbo.size
        fbo.clear(red=self.max_depth, depth=1.0)
        cam32 = cam.astype(np.float32)
        for b in range(n_env):
            fbo.viewport = ((b % cols) * n, (b // cols) * n, n, n)
            self._program["u_mvp"].write(mvps[b].tobytes())
            self._program["u_cam"].value = tuple(cam32[b])
            self._program["u_fwd"].value = (float(cos_yaw[b]), float(sin_yaw[b]), 0.0)
            self._vaos[scene_index[b]].render()
        fbo.read_into(readback, components=1, dtype="f4")
        # GL rows run bottom-up; tile (ty, tx) holds view ty * cols + tx.
        tiles = readback[:, ::-1].transpose(0, 2, 1, 3).reshape(rows * cols, n, n)
        np.copyto(out.reshape(n_env, n, n), tiles[:n_env])

    def _view_projections(self, cam: np.ndarray, cos_yaw: np.ndarray, sin_yaw: np.ndarray) -> np.ndarray:
        """(B, 4, 4) float32 projection @ view, transposed (column-major, as GL reads it)."""
        n_env = len(cam)
        fwd = np.column_stack([cos_yaw, sin_yaw, np.zeros(n_env)])
        right = np.column_stack([sin_yaw, -cos_yaw, np.zeros(n_env)])
        up = np.broadcast_to([0.0, 0.0, 1.0], (n_env, 3))
        view = np.zeros((n_env, 4, 4))
        view[:, 0, :3], view[:, 1, :3], view[:, 2, :3] = right, up, -fwd  # GL eye looks along -z
        view[:, :3, 3] = -np.einsum("bij,bj->bi", view[:, :3, :3], cam)
        view[:, 3, 3] = 1.0
        near, far = NEAR_PLANE, self.max_depth
        proj = np.zeros((4, 4))
        proj[0, 0] = proj[1, 1] = self._focal
        proj[2, 2] = (far + near) / (near - far)
        proj[2, 3] = 2.0 * far * near / (near - far)
        proj[3, 2] = -1.0
        return np.ascontiguousarray((proj @ view).transpose(0, 2, 1), dtype=np.float32)

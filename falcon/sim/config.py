"""Typed configuration of the batched simulator: every default is written here (conf/env/ holds changes).

Every field has its unit in the comment. ``validate()`` raises
:class:`~falcon.errors.FalconInputError` naming the key and the accepted values,
so an impossible config fails at construction, not ten thousand steps later.
The TorchRL layer's :class:`falcon.envs.config.EnvConfig` extends it with the
dataset and the env's own reward.
"""

from __future__ import annotations

from dataclasses import dataclass

from falcon.errors import FalconInputError

EPISODE_ORDERS = ("random", "sequential")
RENDERER_BACKENDS = ("auto", "embree", "gl")


def invalid(key: str, value: object, accepted: str) -> FalconInputError:
    """The error for an impossible ``env.<key>`` value."""
    return FalconInputError(f"invalid value {value!r}; accepted: {accepted}", path="env config", field=f"env.{key}")


@dataclass
class SimConfig:
    """Batched simulator settings (SPEC §1, §3)."""

    num_envs: int = 16  # B, sub-environments stepped together in one batched env
    resolution: int = 128  # depth image side, pixels (paper 256)
    max_steps: int = 500  # steps before truncation
    dt: float = 0.25  # seconds of simulated time per step
    success_distance: float = 0.2  # metres, geodesic, for success on STOP
    humans: bool = True  # False: no humans (PointNav pretraining)
    max_humans: int = 6  # M, slots for humans in privileged tensors
    future_horizon: int = 5  # H, steps of time-indexed human futures
    end_on_human_collision: bool = True  # terminate the episode when the robot touches a human
    humans_avoid_robot: bool = False  # humans treat the robot as an ORCA agent
    episode_order: str = "random"  # random (training) | sequential (evaluation: each episode once, in order)
    psc_distance: float = 1.0  # metres, PSC counts steps with every human at least this far
    renderer_threads: int | None = None  # ray-casting threads (None: all cores; collection workers: their share)
    render_terminal: bool = False  # render the last frame of terminated episodes too (no policy or value reads it)
    renderer_backend: str = "auto"  # depth renderer: auto (gl if an EGL context opens, else embree) | embree (pip-only ray casting) | gl (moderngl + EGL, faster)

    episode_cache_mib: float = 1024.0  # MiB for the episodes' goal fields, computed once at start when all fit (else an LRU)

    def validate(self) -> SimConfig:
        bad = invalid
        if self.episode_order not in EPISODE_ORDERS:
            raise bad("episode_order", self.episode_order, " | ".join(EPISODE_ORDERS))
        if self.renderer_backend not in RENDERER_BACKENDS:
            raise bad("renderer_backend", self.renderer_backend, " | ".join(RENDERER_BACKENDS))
        if self.renderer_backend == "gl":  # fail here, not in a collection worker: probed once per process
            from falcon.sim.camera.depth_gl import GL_NEEDS, gl_probe

            usable, why = gl_probe()
            if not usable:
                raise bad("renderer_backend", "gl", f"auto (gl where it runs, else embree) | embree | gl once "
                          f"{GL_NEEDS} are installed; gl cannot run here: {why}")
        if not isinstance(self.num_envs, int) or self.num_envs < 1:
            raise bad("num_envs", self.num_envs, "an integer >= 1")
        if not isinstance(self.resolution, int) or not 8 <= self.resolution <= 1024:
            raise bad("resolution", self.resolution, "an integer in [8, 1024]")
        if not isinstance(self.max_steps, int) or self.max_steps < 1:
            raise bad("max_steps", self.max_steps, "an integer >= 1")
        if not self.dt > 0:
            raise bad("dt", self.dt, "seconds > 0")
        if not self.success_distance > 0:
            raise bad("success_distance", self.success_distance, "metres > 0")
        if not isinstance(self.max_humans, int) or not 0 <= self.max_humans <= 32:
            raise bad("max_humans", self.max_humans, "an integer in [0, 32]")
        if not isinstance(self.future_horizon, int) or self.future_horizon < 1:
            raise bad("future_horizon", self.future_horizon, "an integer >= 1")
        if not self.psc_distance > 0:
            raise bad("psc_distance", self.psc_distance, "metres > 0")
        if isinstance(self.episode_cache_mib, bool) or not (isinstance(self.episode_cache_mib, (int, float))
                                                              and self.episode_cache_mib >= 0):
            raise bad("episode_cache_mib", self.episode_cache_mib, "MiB >= 0")
        return self

"""The oracle-policy interface shared by the baselines: privileged keys in, ``action`` out.

An :class:`OraclePolicy` is a ``TensorDictModuleBase`` like the learned policies,
so an evaluator, ``env.rollout`` or a collector treats all of them alike. It
reads only the robot pose and privileged state (``keys.PRIVILEGED``), never the
depth image, and writes ``keys.ACTION`` ``(B,)`` int64. It keeps per-row state
(the current path of each sub-environment) between calls and starts afresh for
a row whose ``is_init`` flag is set (the ``InitTracker`` of ``make_env``) or
whose goal changed.

Static knowledge of the world (navigation grids, ORCA obstacles, robot sizes)
comes from the env at construction, through :func:`world_of`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from falcon import keys
from falcon.sim.robot import FORWARD, TURN_LEFT, TURN_RIGHT
from falcon.errors import FalconInputError


@dataclass(frozen=True)
class OracleWorld:
    """What an oracle baseline knows of the world, read once from the env."""

    navgrids: list  # falcon.sim.navigation.navgrid.NavGrid per scene (index = scene_index)
    obstacle_sets: list | None  # falcon.sim.crowd.obstacles.ObstacleSet per scene, or None
    robot_radius: float = 0.25  # m
    forward_step: float = 0.25  # m per FORWARD
    turn_angle_deg: float = 10.0  # degrees per TURN_LEFT / TURN_RIGHT
    dt: float = 0.25  # s per step
    success_distance: float = 0.2  # m, geodesic, STOP succeeds below it
    human_radius: float = 0.3  # m

    @property
    def speed(self) -> float:
        """Robot forward speed (m/s)."""
        return self.forward_step / self.dt


def world_of(env) -> OracleWorld:
    """The :class:`OracleWorld` of a :class:`~falcon.envs.socialnav_env.SocialNavEnv` (transformed or not)."""
    base = env
    while hasattr(base, "base_env"):  # TransformedEnv, possibly nested
        base = base.base_env
    sim = getattr(base, "sim", None)
    if sim is None or not hasattr(sim, "world"):
        raise FalconInputError(
            f"an oracle baseline needs a SocialNavEnv (navigation grids and obstacles), got {type(base).__name__}",
            field="env")
    robot = sim.robot_cfg
    crowd_cfg = getattr(getattr(sim, "crowd", None), "cfg", None)
    return OracleWorld(
        navgrids=list(sim.world.navgrids),
        obstacle_sets=list(sim.world.obstacle_sets),
        robot_radius=float(robot.radius),
        forward_step=float(robot.forward_step),
        turn_angle_deg=float(robot.turn_angle_deg),
        dt=float(sim.cfg.dt),
        success_distance=float(sim.cfg.success_distance),
        human_radius=float(getattr(crowd_cfg, "human_radius", 0.3)),
    )


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles (rad) to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


#: rad added to half a turn: a bearing exactly between two reachable headings is met from either side although
#: the pose is float32 and its yaw the sum of many turns (1e-9 was not: the robot swung left and right forever)
_TIE_MARGIN = 1e-3


def effective_tolerance(tolerance, turn_angle: float) -> np.ndarray:
    """A heading tolerance (rad) of at least half a turn: a smaller one could never be
    met, and the robot would swing left and right forever."""
    return np.maximum(np.asarray(tolerance, dtype=np.float64), 0.5 * turn_angle + _TIE_MARGIN)


def turn_or_forward(yaw: np.ndarray, desired: np.ndarray, tolerance: np.ndarray, turn_angle: float) -> np.ndarray:
    """FORWARD where the heading is within ``tolerance`` (rad) of ``desired`` (rad), else the turn toward it."""
    err = wrap_angle(np.asarray(desired) - np.asarray(yaw))
    tol = effective_tolerance(tolerance, turn_angle)
    return np.where(np.abs(err) <= tol, FORWARD, np.where(err > 0, TURN_LEFT, TURN_RIGHT)).astype(np.int64)


class OraclePolicy(TensorDictModuleBase):
    """Base of the oracle baselines: tensordict I/O, episode starts, per-row state.

    Subclasses define ``act(obs) -> (B,) int64`` on numpy arrays, one row per
    sub-environment (``obs`` maps the short names of :attr:`OBS_KEYS`, plus those
    a subclass adds in ``extra_keys``, to arrays with the batch dimension first),
    and ``reset(rows=None)`` that forgets the state of the rows of a bool mask
    (all rows when None); they may extend ``_resize(n)`` to allocate per-row arrays.
    """

    #: short name -> tensordict key of everything an oracle may read
    OBS_KEYS = {
        "pose": keys.ROBOT_POSE,
        "goal": keys.GOAL_WORLD,
        "scene": keys.SCENE_INDEX,
        "geodesic": keys.GEODESIC_TO_GOAL,
    }
    extra_keys: dict = {}

    def __init__(self, world: OracleWorld):
        super().__init__()
        if not world.navgrids:
            raise FalconInputError("needs at least one navigation grid", field="navgrids")
        self.world = world
        self.turn_angle = math.radians(world.turn_angle_deg)
        names = {**self.OBS_KEYS, **self.extra_keys}
        self._names = names
        self.in_keys = list(names.values()) + [keys.IS_INIT]
        self.out_keys = [keys.ACTION]
        self._num_rows = 0

    @classmethod
    def from_env(cls, env, **config):
        """Build for ``env`` (a SocialNavEnv, transformed or not); ``config`` goes to the subclass.

        The oracles act with the paper's discrete actions: an ``env.action=velocity`` env is refused in one line.
        """
        from falcon.modules.actor_critic import spec_action

        action = spec_action(env.action_spec)
        if action != "discrete":
            raise FalconInputError(f"the {cls.__name__} oracle acts with the discrete actions but this env takes "
                                   f"{action} commands; run it with env.action=discrete", field="env.action")
        return cls(world_of(env), **config)

    # --- per-row state ---------------------------------------------------------------
    def _resize(self, n: int) -> None:
        """Called when the batch size changes (subclasses extend it to allocate per-row arrays)."""
        self._num_rows = n

    # --- TensorDictModuleBase --------------------------------------------------------
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        batch = tensordict.batch_size
        obs = {}
        for name, key in self._names.items():
            value = tensordict.get(key, None)
            if value is None:
                raise FalconInputError(f"the tensordict has no {key!r}; an oracle baseline needs the env's privileged keys",
                                       field=str(key))
            value = value.detach().cpu().numpy()
            obs[name] = value.reshape((-1,) + value.shape[len(batch):])
        n = obs["pose"].shape[0]
        if n != self._num_rows:
            self._resize(n)
            self.reset()
        init = tensordict.get(keys.IS_INIT, None)
        if init is not None:
            rows = init.detach().cpu().numpy().reshape(n)
            if rows.any():
                self.reset(rows)
        obs["scene"] = obs["scene"].reshape(n).astype(np.int64)
        obs["geodesic"] = obs["geodesic"].reshape(n).astype(np.float64)
        action = self.act(obs)
        tensordict.set(keys.ACTION, torch.as_tensor(action, dtype=torch.int64, device=tensordict.device).reshape(batch))
        return tensordict

"""Shared worlds for the SocialNav env tests: a tiny built-in dataset and hand-made rooms.

- ``tiny_world`` (session fixture): the ``social-proc-home`` val split cut down to
  2 scenes (a home and an office) x 4 episodes, generated once per test session
  into a temporary folder and loaded once with :func:`falcon.envs.make_env.make_world`.
  Pass it as ``world=`` to ``make_env`` / ``make_base_env`` / the gym env so that
  no test loads scenes again. Build configs for it with :func:`tiny_config`.
- :func:`room_world`: an empty walled room (no furniture) with hand-made
  episodes (:func:`episode`), for situations a test has to control exactly: a
  straight run to a goal, a human walking at the robot, a human standing in
  front of the camera.

``tests/conftest.py`` loads this module as a pytest plugin, so its fixtures are
available to every test; import the helpers (``tiny_config``, ``room_world``,
``episode``, ``room_config``) from it.
"""

from __future__ import annotations

import numpy as np
import pytest

from falcon.envs.config import EnvConfig
from falcon.sim.episodes.episodes import Episode
from falcon.envs.make_env import NAVGRID_CELL, make_world
from falcon.sim.navigation.navgrid import build_navgrid
from falcon.sim.crowd.obstacles import ObstacleSet, obstacles_for_navgrid
from falcon.sim.scenes.boxes import boxes_mesh
from falcon.sim.scenes.scene import Scene
from falcon.sim.simulator import SimWorld

#: dataset options of the tiny world (forwarded to the built-in dataset builder)
TINY_EXTRA = {"num_scenes": 2, "episodes_per_scene": 4}
ROOM_ID = "room/empty_room.glb"
WALL_HEIGHT = 2.5  # m
WALL_THICKNESS = 0.2  # m


def tiny_config(data_dir, **overrides) -> EnvConfig:
    """An :class:`EnvConfig` of the tiny world: 16² depth, one renderer thread, 1 env unless overridden."""
    values = {"dataset": "social-proc-home", "split": "val", "data_dir": str(data_dir), "extra": dict(TINY_EXTRA),
              "num_envs": 1, "resolution": 16, "renderer_threads": 1}
    values.update(overrides)
    return EnvConfig(**values).validate()


@pytest.fixture(scope="session")
def tiny_data_dir(tmp_path_factory):
    """The cache folder the tiny dataset is generated into (once per session)."""
    return tmp_path_factory.mktemp("falcon-data")


@pytest.fixture(scope="session")
def tiny_world(tiny_data_dir) -> SimWorld:
    """The tiny world: 2 procedural scenes x 4 episodes, every episode with humans."""
    world = make_world(tiny_config(tiny_data_dir))
    assert len(world.scenes) == 2 and len(world.episodes) == 8
    assert all(e.human_num > 0 for e in world.episodes)
    return world


# --- hand-made rooms -----------------------------------------------------------------
def room_scene(size=(8.0, 6.0)) -> Scene:
    """An empty room with its floor at z = 0 over ``[0, sx] x [0, sy]`` (metres), walled all round."""
    sx, sy = size
    t, h = WALL_THICKNESS, WALL_HEIGHT
    lo = np.array([[-t, -t, -0.1], [-t, -t, 0.0], [-t, sy, 0.0], [-t, -t, 0.0], [sx, -t, 0.0]])
    hi = np.array([[sx + t, sy + t, 0.0], [sx + t, 0.0, h], [sx + t, sy + t, h], [0.0, sy + t, h], [sx + t, sy + t, h]])
    return Scene(mesh=boxes_mesh(lo, hi), name="empty_room", source=None, to_project=np.eye(4), meta={})


def episode(start, goal, yaw: float = 0.0, humans=(), speeds=None, episode_id: str = "0") -> Episode:
    """A hand-made episode in the room: ``humans`` is a list of (start, goal 1, goal 2) points."""
    wps = np.asarray(humans, dtype=np.float64).reshape(-1, 3, 2)
    spd = np.full(len(wps), 1.0) if speeds is None else np.asarray(speeds, dtype=np.float64).reshape(len(wps))
    start, goal = np.asarray(start, dtype=np.float64), np.asarray(goal, dtype=np.float64)
    return Episode(episode_id=episode_id, scene_id=ROOM_ID, start=start, start_yaw=float(yaw), goal=goal,
                   geodesic_distance=float(np.linalg.norm(goal - start)), human_waypoints=wps,
                   human_start_yaw=np.zeros(len(wps)), human_speeds=spd)


_ROOMS: dict = {}


def room_world(episodes, size=(8.0, 6.0)) -> SimWorld:
    """A :class:`SimWorld` of the empty room (scene, grid and obstacles built once per size) and ``episodes``."""
    key = tuple(size)
    if key not in _ROOMS:
        scene = room_scene(size)
        grid = build_navgrid(scene, cell=NAVGRID_CELL, robot_radius=0.25)
        _ROOMS[key] = (scene, grid, ObstacleSet.from_polygons(obstacles_for_navgrid(grid)))
    scene, grid, obstacles = _ROOMS[key]
    return SimWorld.build([ROOM_ID], [scene], [grid], [obstacles], list(episodes))


def room_config(**overrides) -> EnvConfig:
    """Config for a :func:`room_world` env (the dataset fields are unused when ``world=`` is given)."""
    values = {"num_envs": 1, "resolution": 16, "renderer_threads": 1, "episode_order": "sequential"}
    values.update(overrides)
    return EnvConfig(**values).validate()

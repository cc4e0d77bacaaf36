"""A small generated SocialNav world for the baseline and evaluator tests (real scenes, real simulator).

Procedural ``home`` scenes, their navigation grids and ORCA obstacles, and
episodes from the datasets' own sampler (robot start and goal 3-12 m apart on
the scene's island, humans as SPEC §3 describes), without the dataset cache on
disk. Optionally the first human of each episode walks the robot's route the
other way (a frontal approach), so that human-blind and human-aware policies
differ within a few episodes.
"""

from __future__ import annotations

import numpy as np

from falcon.envs.config import EnvConfig
from falcon.sim.episodes.episode_sampler import EpisodeSamplerConfig, sample_episodes
from falcon.sim.episodes.episodes import Episode
from falcon.envs.make_env import make_env
from falcon.sim.navigation.navgrid import build_navgrid
from falcon.sim.crowd.obstacles import ObstacleSet, obstacles_from_grid
from falcon.sim.scenes.procedural import generate_scene
from falcon.sim.simulator import SimWorld


_SCENES: dict = {}


def scene_assets(seeds=(0, 1)):
    """(scenes, grids, obstacle sets) of procedural homes, cached per process."""
    key = tuple(seeds)
    if key not in _SCENES:
        scenes = [generate_scene("home", s) for s in seeds]
        grids = [build_navgrid(s, cell=0.05, robot_radius=0.25) for s in scenes]
        obstacles = [ObstacleSet.from_polygons(obstacles_from_grid(g.free, g.origin, g.cell)) for g in grids]
        _SCENES[key] = (scenes, grids, obstacles)
    return _SCENES[key]


def make_episodes(n: int, seed: int = 0, humans: bool = True, frontal: bool = False, seeds=(0, 1)) -> list[Episode]:
    """``n`` episodes (the dataset sampler's) spread over the scenes of :func:`scene_assets`, deterministic in ``seed``.

    ``frontal``: the first human of every episode walks from the robot's goal to its start.
    """
    scenes, grids, _ = scene_assets(seeds)
    rng = np.random.default_rng(seed)
    per_scene = [n // len(scenes) + (k < n % len(scenes)) for k in range(len(scenes))]
    out = []
    for k, (scene, grid) in enumerate(zip(scenes, grids)):
        out += sample_episodes(grid, scene.name, per_scene[k], rng, EpisodeSamplerConfig(), id_start=len(out))
    for ep in out:
        if not humans:
            ep.human_waypoints, ep.human_speeds, ep.human_start_yaw = np.zeros((0, 3, 2)), np.zeros(0), np.zeros(0)
        elif frontal and ep.human_num:
            ep.human_waypoints = ep.human_waypoints.copy()
            ep.human_waypoints[0, 0], ep.human_waypoints[0, 1] = ep.goal, ep.start
    return out


def make_world(episodes, seeds=(0, 1)) -> SimWorld:
    scenes, grids, obstacles = scene_assets(seeds)
    return SimWorld.build([s.name for s in scenes], scenes, grids, obstacles, episodes)


def env_config(num_envs: int = 8, humans: bool = True, resolution: int = 16, max_steps: int = 300) -> EnvConfig:
    return EnvConfig(num_envs=num_envs, humans=humans, resolution=resolution, max_steps=max_steps,
                     episode_order="sequential", split="test", renderer_threads=1)


def make_test_env(world: SimWorld, cfg: EnvConfig, seed: int = 0):
    """The evaluation env over ``world``: ``make_env`` (SocialNavEnv + InitTracker + reward stack)."""
    return make_env(cfg, seed=seed, world=world)

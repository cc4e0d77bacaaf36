"""Build a SocialNav environment from config: dataset → scenes → grids → simulator → TorchRL env.

``make_world`` loads what is static (scenes, navigation grids, ORCA obstacles,
episodes) once; ``make_env`` wraps it into a batched :class:`SocialNavEnv` with
the SPEC §4 reward transforms and the bookkeeping transforms the collector needs.
"""

from __future__ import annotations

import logging
from pathlib import Path

from torchrl.envs import Compose, InitTracker, TransformedEnv

from falcon.envs.config import DATASETS, EnvConfig
from falcon.sim.episodes.datasets import load_dataset
from falcon.sim.episodes.episodes import load_episodes
from falcon.sim.navigation.navgrid import build_navgrid
from falcon.sim.crowd.obstacles import ObstacleSet, obstacles_for_navgrid
from falcon.sim.robot import RobotConfig
from falcon.sim.simulator import SimWorld, SocialNavSimulator
from falcon.envs.socialnav_env import SocialNavEnv
from falcon.envs.transforms.stack import RewardConfig, build_reward_transforms
from falcon.errors import FalconInputError

log = logging.getLogger(__name__)

NAVGRID_CELL = 0.05  # metres, navigation grid cell (SPEC §2)


def make_world(cfg: EnvConfig, robot: RobotConfig | None = None) -> SimWorld:
    """Scenes, grids, obstacles and episodes of ``cfg.dataset`` / ``cfg.split``."""
    cfg.validate()
    robot = robot or RobotConfig(dt=cfg.dt)
    scenes: dict = {}  # scene_id -> Scene, filled by the loaders
    grids: dict = {}  # scene_id -> NavGrid
    if cfg.dataset in DATASETS:
        episodes = load_dataset(cfg.dataset, cfg.split, root=cfg.data_dir, scenes=scenes, navgrids=grids,
                                **{"robot_radius": robot.radius, "navgrid_cell": NAVGRID_CELL, **cfg.extra})[1]
    else:
        path = Path(cfg.dataset)
        if not path.name.endswith(".json.gz") or not path.is_file():
            raise FalconInputError(
                f"not a built-in dataset and not an episode file (*.json.gz) on disk; accepted: {', '.join(DATASETS)} "
                "or the path of a Habitat PointNav-v1 episode file",
                path=path, field="env.dataset")
        if cfg.scenes_dir is None:
            raise FalconInputError("an episode file needs env.scenes_dir, the folder its scene_id paths are relative to",
                                   path=path, field="env.scenes_dir")
        episodes = load_episodes(path, cfg.scenes_dir, scenes=scenes, navgrids=grids,
                                 navgrid_cell=NAVGRID_CELL, robot_radius=robot.radius)
    if cfg.max_episodes is not None:  # a prefix: its scenes only, and only its episodes prepared
        episodes = episodes[: cfg.max_episodes]
    scene_ids = sorted({e.scene_id for e in episodes})
    for sid in scene_ids:  # loaders fill the caches; build what a loader left out
        if sid not in grids:
            grids[sid] = build_navgrid(scenes[sid], cell=NAVGRID_CELL, robot_radius=robot.radius)
    obstacles = [ObstacleSet.from_polygons(obstacles_for_navgrid(grids[s])) for s in scene_ids]
    log.info("loaded %d scenes, %d episodes (%s/%s)", len(scene_ids), len(episodes), cfg.dataset, cfg.split)
    return SimWorld.build(scene_ids, [scenes[s] for s in scene_ids], [grids[s] for s in scene_ids], obstacles, episodes)


def make_base_env(cfg: EnvConfig, seed: int = 0, world: SimWorld | None = None,
                  robot: RobotConfig | None = None, device: str = "cpu") -> SocialNavEnv:
    """The bare batched env (no transforms)."""
    robot = robot or RobotConfig(dt=cfg.dt)
    world = world or make_world(cfg, robot)
    return SocialNavEnv(SocialNavSimulator(world, cfg, robot=robot, seed=seed), device=device)


def make_env(cfg: EnvConfig, reward_cfg: RewardConfig | dict | None = None, seed: int = 0,
             world: SimWorld | None = None, device: str = "cpu") -> TransformedEnv:
    """The training/evaluation env: :class:`SocialNavEnv` + ``InitTracker`` + the SPEC §4 reward stack.

    ``cfg.env_reward`` must be ``"zero"`` here (the transforms add every term);
    use :func:`make_base_env` for the env's own PointNav reward.
    """
    if cfg.env_reward != "zero":
        raise FalconInputError("make_env adds the reward transforms, so the env's own reward must be zero",
                               path="env config", field="env.env_reward")
    base = make_base_env(cfg, seed=seed, world=world, device=device)
    env = TransformedEnv(base, Compose(InitTracker(), build_reward_transforms(reward_cfg)))
    env.set_seed(seed)
    return env

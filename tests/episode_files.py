"""A small valid episode file and its scenes folder, for the episode-file validation and fuzz tests.

The scene is a two-room top-down map (two 3.9 m rooms split by a wall) exported
as a ``.glb`` with a z-up stage config, so loading it is fast; its heights go in
the file coordinate :func:`file_up_index` names.
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np

from falcon.sim.episodes.episode_sampler import EpisodeSamplerConfig, sample_episodes
from falcon.sim.episodes.episodes import episode_to_json
from falcon.sim.navigation.navgrid import build_navgrid
from falcon.sim.scenes.loading import load_scene
from falcon.sim.scenes.procedural import export_scene
from falcon.sim.scenes.topdown import scene_from_topdown

ROOMS_ID = "maps/two_rooms.glb"


def make_scenes_dir(root: Path) -> Path:
    """``root/maps/two_rooms.glb`` (+ its metadata); returns ``root``."""
    grid = np.full((42, 82), -1, dtype=np.int32)
    grid[1:-1, 1:40] = 0
    grid[1:-1, 42:-1] = 0
    export_scene(scene_from_topdown(grid, cell=0.1, name="two_rooms"), root / "maps")
    return root


def loaded_scene(scenes_dir: Path):
    """``(scene, navgrid)`` of the two-room map as the loader builds them (default cell and radius)."""
    scene = load_scene(scenes_dir / ROOMS_ID)
    return scene, build_navgrid(scene)


def file_up_index(scenes_dir: Path) -> int:
    """Index of the file-frame coordinate that is height (the map's stage config says z up)."""
    scene, _ = loaded_scene(scenes_dir)
    return int(np.argmax(np.abs(scene.to_project[2, :3])))


def valid_records(scenes_dir: Path, num: int = 2) -> list[dict]:
    """``num`` Habitat PointNav-v1 records on the two-room map, each with at least one human."""
    scene, grid = loaded_scene(scenes_dir)
    cfg = EpisodeSamplerConfig(min_geodesic=1.0, max_geodesic=3.0, hard_share=0.0)
    episodes = [e for e in sample_episodes(grid, ROOMS_ID, 4 * num, np.random.default_rng(0), cfg)
                if e.human_num >= 1][:num]
    assert len(episodes) == num
    return [episode_to_json(e, scene) for e in episodes]


def write_records(path: Path, records) -> Path:
    path.write_bytes(gzip.compress(json.dumps({"episodes": records}).encode()))
    return path

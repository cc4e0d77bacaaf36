"""``falcon-data episodes``: write an episode dataset for any folder of scenes.

    falcon-data episodes --scenes DIR --out FILE.json.gz --num 50 --seed 0 [--split val]

Every scene file under ``DIR`` (``.glb``/``.gltf``/``.obj``/``.ply``/``.npy``,
searched recursively) gets ``--num`` episodes; ``scene_id`` is the file's path
relative to ``DIR``, as Habitat writes it, so ``load_episodes(FILE, DIR)`` (or
``env.dataset=FILE env.scenes_dir=DIR``) reads the result. The same seed and
split give the same bytes; different splits of one seed differ.
"""

from __future__ import annotations

import argparse
import zlib
from pathlib import Path

import numpy as np
from tqdm import tqdm

from falcon.cli.data_scenes import _non_negative_int, _positive_int
from falcon.sim.episodes.episode_sampler import EpisodeSamplerConfig, sample_episodes
from falcon.sim.episodes.episodes import save_episodes
from falcon.sim.episodes.scene_ids import scene_path
from falcon.sim.navigation.navgrid import build_navgrid
from falcon.sim.scenes.loading import MESH_SUFFIXES, load_scene
from falcon.errors import FalconInputError

SCENE_SUFFIXES = MESH_SUFFIXES + (".npy",)


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``episodes`` subcommand."""
    d = EpisodeSamplerConfig()
    p = sub.add_parser("episodes", help="generate a Habitat PointNav-v1 episode file for a folder of scenes",
                       description="Generate seeded SocialNav episodes (SPEC §10) for every scene under --scenes.")
    p.add_argument("--scenes", type=Path, required=True, help="folder of scene files (searched recursively)")
    p.add_argument("--out", type=Path, required=True, help="episode file to write (*.json.gz)")
    p.add_argument("--num", type=_positive_int, required=True, help="episodes per scene")
    p.add_argument("--seed", type=_non_negative_int, default=0, help="seed (default: 0)")
    p.add_argument("--split", default="train", help="split name, mixed into the seed (default: train)")
    p.add_argument("--min-geodesic", type=float, default=d.min_geodesic, help=f"metres (default: {d.min_geodesic})")
    p.add_argument("--max-geodesic", type=float, default=d.max_geodesic, help=f"metres (default: {d.max_geodesic})")
    p.add_argument("--hard-share", type=float, default=d.hard_share,
                   help=f"share of episodes with geodesic/Euclidean >= {d.hard_ratio} (default: {d.hard_share})")
    p.add_argument("--cell", type=float, default=0.05, help="navigation grid cell in metres (default: 0.05)")
    p.add_argument("--robot-radius", type=float, default=0.25, help="robot radius in metres (default: 0.25)")
    p.add_argument("--content", action="store_true",
                   help="Habitat layout: an empty FILE plus content/<scene>.json.gz per scene beside it")
    p.set_defaults(func=run_episodes)


def find_scenes(root: Path) -> list[Path]:
    """Scene files under ``root``, sorted by relative path."""
    if not root.is_dir():
        raise FalconInputError("not a folder", path=root, field="--scenes")
    found = sorted(p for p in root.rglob("*") if p.is_file() and p.suffix.lower() in SCENE_SUFFIXES)
    if not found:
        raise FalconInputError(f"no scene files ({', '.join(SCENE_SUFFIXES)}) in this folder", path=root,
                               field="--scenes")
    return found


def run_episodes(args: argparse.Namespace) -> int:
    """Sample ``--num`` episodes on every scene and write them."""
    if not args.out.name.endswith(".json.gz"):
        raise FalconInputError("the episode file must end in .json.gz", path=args.out, field="--out")
    if not (args.cell > 0 and args.robot_radius > 0):
        raise FalconInputError(f"must be positive, got cell {args.cell}, robot radius {args.robot_radius}",
                               field="--cell/--robot-radius")
    cfg = EpisodeSamplerConfig(min_geodesic=args.min_geodesic, max_geodesic=args.max_geodesic,
                               hard_share=args.hard_share)
    scenes, episodes = {}, []
    paths = find_scenes(args.scenes)
    sids = [path.relative_to(args.scenes).as_posix() for path in paths]
    for path, sid in zip(paths, sids):  # a link out of the folder: the loader would refuse its episodes
        scene_path(args.scenes, sid, source=path)
    for path, sid in tqdm(list(zip(paths, sids)), desc="episodes", unit="scene"):
        scenes[sid] = load_scene(path)
        grid = build_navgrid(scenes[sid], cell=args.cell, robot_radius=args.robot_radius)
        rng = np.random.default_rng([args.seed, zlib.crc32(f"{args.split}/{sid}".encode())])
        episodes += sample_episodes(grid, sid, args.num, rng, cfg, id_start=len(episodes))
    save_episodes(args.out, episodes, scenes, content=args.content)
    humans = sum(e.human_num for e in episodes)
    print(f"wrote {len(episodes)} episodes ({len(paths)} scenes, {humans} humans in all) to {args.out}")
    return 0

"""``falcon-data scenes`` (generate procedural scenes) and ``falcon-data scene-info`` (inspect one).

    falcon-data scenes --family home --num 10 --seed 0 --out DIR
    falcon-data scene-info PATH [--up y] [--cell 0.1] [--json] [--png FILE]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from falcon.sim.navigation.navgrid import NavGrid, build_navgrid
from falcon.sim.scenes.procedural import FAMILIES, export_scene, generate_scene
from falcon.sim.scenes.loading import load_scene
from falcon.sim.scenes.scene import UP_AXES
from falcon.sim.scenes.topdown import load_topdown
from falcon.atomic import atomic_path
from falcon.errors import FalconInputError


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``scenes`` and ``scene-info`` subcommands."""
    p = sub.add_parser("scenes", help="generate seeded procedural scenes (.glb + .json metadata)",
                       description="Generate procedural indoor scenes; seeds SEED .. SEED+NUM-1, same seed -> same bytes.")
    p.add_argument("--family", choices=FAMILIES, default="home", help="layout family (default: home)")
    p.add_argument("--num", type=_positive_int, default=10, help="number of scenes (default: 10)")
    p.add_argument("--seed", type=_non_negative_int, default=0, help="first seed (default: 0)")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.set_defaults(func=run_scenes)

    p = sub.add_parser("scene-info", help="bounds, triangles, free/navigable area and islands of a scene",
                       description="Inspect a scene mesh (.glb/.gltf/.obj/.ply) or a top-down map (.npy).")
    p.add_argument("path", type=Path, help="scene mesh or .npy top-down map (-1 blocked, >= 0 navigable)")
    p.add_argument("--up", choices=UP_AXES, default=None, help="file up axis (default: stage config, else detected)")
    p.add_argument("--scale", type=_positive_float, default=None, help="file units -> metres (default: stage config, else 1)")
    p.add_argument("--cell", type=_positive_float, default=0.05, help="navigation grid cell in metres (default: 0.05)")
    p.add_argument("--map-cell", type=_positive_float, default=0.1, help="cell of a .npy map in metres (default: 0.1)")
    p.add_argument("--robot-radius", type=float, default=0.25, help="erosion radius in metres (default: 0.25)")
    p.add_argument("--robot-height", type=_positive_float, default=1.5, help="top of the obstacle band in metres (default: 1.5)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument("--png", type=Path, default=None, help="write a top-down image of the occupancy grid")
    p.set_defaults(func=run_scene_info)


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _non_negative_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def _positive_float(text: str) -> float:
    value = float(text)
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def run_scenes(args: argparse.Namespace) -> int:
    """Generate and export ``--num`` scenes."""
    if args.out.exists() and not args.out.is_dir():
        raise FalconInputError("exists and is not a directory", path=args.out, field="--out")
    total = 0.0
    for seed in tqdm(range(args.seed, args.seed + args.num), desc=f"{args.family} scenes", unit="scene"):
        scene = generate_scene(args.family, seed)
        export_scene(scene, args.out)
        total += scene.meta["area_m2"]
    print(f"wrote {args.num} {args.family} scenes (seeds {args.seed}..{args.seed + args.num - 1}, "
          f"{total:.0f} m² in all) to {args.out}")
    return 0


def scene_info(args: argparse.Namespace) -> tuple[dict, NavGrid]:
    """The report of ``scene-info`` as a dict, and the grid it was computed on."""
    if args.path.suffix.lower() == ".npy":
        scene = load_topdown(args.path, cell=args.map_cell)
    else:
        scene = load_scene(args.path, up=args.up, scale=args.scale)
    if args.robot_radius < 0:
        raise FalconInputError(f"must be >= 0 metres, got {args.robot_radius}", field="--robot-radius")
    mesh_info = {
        "path": str(args.path),
        "name": scene.name,
        "triangles": int(len(scene.mesh.faces)),
        "bounds": np.round(scene.mesh.bounds, 4).tolist(),
    }
    try:
        grid = build_navgrid(scene, cell=args.cell, robot_radius=args.robot_radius, robot_height=args.robot_height)
    except FalconInputError as err:  # e.g. no floor: the mesh figures are still worth reporting
        err.partial_info = {**mesh_info, "meta": scene.meta}
        raise
    islands = np.sort(grid.island_areas[1:])[::-1]
    info = {
        **mesh_info,
        "floor_z": round(grid.floor_z, 4) + 0.0,  # no -0.0
        "cell": grid.cell,
        "robot_radius": grid.robot_radius,
        "robot_height": args.robot_height,
        "grid_shape": list(grid.shape),
        "free_area_m2": round(grid.free_area_m2, 4),
        "navigable_area_m2": round(grid.navigable_area_m2, 4),
        "num_islands": grid.num_islands,
        "islands_m2": [round(float(a), 4) for a in islands],
        "meta": scene.meta,
    }
    return info, grid


def run_scene_info(args: argparse.Namespace) -> int:
    """Print the report (text or JSON); optionally write the PNG.

    A mesh that loads but has no usable floor still gets its mesh figures
    (triangles, bounds) printed with ``--json``; the error line follows on stderr (exit 2).
    """
    try:
        info, grid = scene_info(args)
    except FalconInputError as err:
        if args.json and hasattr(err, "partial_info"):
            print(json.dumps({**err.partial_info, "error": str(err)}))
        raise
    if args.png is not None:
        write_png(grid, args.png)
        info["png"] = str(args.png)
    if args.json:
        print(json.dumps(info))
        return 0
    (x0, y0, z0), (x1, y1, z1) = info["bounds"]
    islands = ", ".join(f"{a:.2f}" for a in info["islands_m2"][:8]) + (" ..." if info["num_islands"] > 8 else "")
    print(f"{info['path']}: {info['triangles']} triangles")
    print(f"  bounds      x [{x0:.2f}, {x1:.2f}]  y [{y0:.2f}, {y1:.2f}]  z [{z0:.2f}, {z1:.2f}] m (z up)")
    print(f"  floor       z = {info['floor_z']:.3f} m; grid {grid.shape[1]} x {grid.shape[0]} cells of {grid.cell} m")
    print(f"  free        {info['free_area_m2']:.2f} m² (before erosion)")
    print(f"  navigable   {info['navigable_area_m2']:.2f} m² (robot radius {grid.robot_radius} m)")
    print(f"  islands     {info['num_islands']}: {islands} m²")
    if args.png is not None:
        print(f"  image       {args.png}")
    return 0


# Colours of the top-down image: blocked, free but too close to obstacles, navigable (largest island), other islands.
_COLOURS = np.array([[40, 40, 48], [150, 150, 160], [250, 250, 245], [240, 180, 90]], dtype=np.uint8)


def occupancy_image(grid: NavGrid) -> np.ndarray:
    """``(ny, nx, 3)`` uint8 image, +y up (row 0 is the grid's top row)."""
    kind = np.where(grid.free, 1, 0)
    kind = np.where(grid.navigable, 3, kind)
    kind = np.where(grid.islands == grid.largest_island(), 2, kind) if grid.num_islands else kind
    return _COLOURS[kind][::-1]


def write_png(grid: NavGrid, path: Path) -> None:
    """Write the occupancy image atomically."""
    from PIL import Image

    path = Path(path)
    if not path.parent.is_dir():
        raise FalconInputError("the directory does not exist", path=path.parent, field="--png")
    with atomic_path(path, suffix=".png") as tmp:
        Image.fromarray(occupancy_image(grid)).save(tmp, format="PNG")

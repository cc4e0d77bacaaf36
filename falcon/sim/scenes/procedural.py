"""Seeded procedural indoor scenes: ``home``, ``office`` and ``hall`` (SPEC §2).

A scene is a floor plan (:mod:`falcon.sim.scenes.layout`) turned into boxes: a floor
slab, a ceiling, walls 2.5-3.0 m high with door openings >= 0.9 m and lintels,
columns (halls) and furniture boxes of varied height (some under 0.5 m, which a
camera at 1.25 m sees only when looking down). Halls are two or three large
rooms joined by ordinary doors and filled with rows of stands along narrow
aisles (:mod:`falcon.sim.scenes.aisles`). Boxes keep the triangle count low
for the ray-cast depth camera.

Every scene is one connected navigable island for a 0.25 m robot: the plan is
connected by construction, furniture keeps door zones clear and keeps 0.6 m
gaps, and a final check on the navigation grid removes (deterministically)
any furniture that still walls off a pocket.

The same ``(family, seed)`` gives the same ``.glb`` bytes.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import trimesh

from falcon.atomic import write_bytes
from falcon.sim.scenes.aisles import aisle_rows
from falcon.sim.scenes.layout import Plan, Rect, bsp_plan, office_plan
from falcon.sim.navigation.navgrid import build_navgrid
from falcon.sim.scenes.boxes import boxes_mesh
from falcon.sim.scenes.scene import Scene, frame_transform
from falcon.errors import FalconInputError

log = logging.getLogger(__name__)

FAMILIES = ("home", "office", "hall")
# Bump a family's version when its scenes change; it seeds the family's generator. hall 2: aisles of stands.
GENERATOR_VERSIONS = {"home": 1, "office": 1, "hall": 2}
WALL_THICKNESS = 0.12  # m
DOOR_HEIGHT = 2.1  # m, lintel bottom (above the robot's 1.5 m)
FURNITURE_GAP = 0.6  # m between furniture items: > robot diameter plus a cell
DOOR_ZONE_DEPTH = 1.2  # m kept clear on each side of a door
CHECK_ROBOT_RADIUS = 0.25  # m, the robot every scene must be connected for
CHECK_CELL = 0.05  # m

# (width, depth, height) ranges in metres; ``wall`` items stand against a wall.
_CATALOGUE = {
    "home": [
        ("sofa", (1.6, 2.2), (0.8, 0.95), (0.75, 0.9), True),
        ("bed", (1.4, 1.8), (1.9, 2.1), (0.45, 0.55), True),
        ("wardrobe", (0.9, 1.8), (0.55, 0.65), (1.9, 2.2), True),
        ("shelf", (0.6, 1.2), (0.3, 0.4), (1.0, 1.9), True),
        ("coffee_table", (0.8, 1.2), (0.5, 0.7), (0.35, 0.45), False),
        ("table", (1.0, 1.6), (0.8, 1.0), (0.72, 0.78), False),
        ("ottoman", (0.4, 0.6), (0.4, 0.6), (0.25, 0.42), False),
    ],
    "office": [
        ("desk", (1.2, 1.6), (0.7, 0.8), (0.72, 0.76), True),
        ("cabinet", (0.4, 0.9), (0.45, 0.6), (0.6, 1.3), True),
        ("bookcase", (0.8, 1.2), (0.35, 0.4), (1.8, 2.0), True),
        ("meeting_table", (1.6, 2.4), (0.9, 1.2), (0.72, 0.76), False),
        ("bin", (0.3, 0.4), (0.3, 0.4), (0.3, 0.45), False),
    ],
    "hall": [
        ("counter", (1.5, 3.0), (0.6, 0.8), (0.9, 1.1), True),
        ("bench", (1.2, 2.0), (0.4, 0.5), (0.4, 0.48), True),
        ("planter", (0.5, 0.9), (0.5, 0.9), (0.3, 0.6), False),
        ("display", (0.8, 1.5), (0.8, 1.5), (1.0, 1.7), False),
    ],
}


def generate_scene(family: str, seed: int, check_connected: bool = True) -> Scene:
    """A deterministic procedural scene of ``family`` (one of :data:`FAMILIES`).

    ``seed``: non-negative int. ``check_connected``: verify (and enforce) one
    navigable island for a 0.25 m robot. The mesh is in the project frame;
    ``to_project`` is the y-up glTF frame the scene is exported in.
    """
    layout = generate_layout(family, seed)
    plan = layout.plan
    meta = {
        "family": family,
        "seed": int(seed),
        "area_m2": round(plan.area_m2, 3),
        "footprint_m": [round(plan.width, 3), round(plan.height, 3)],
        "rooms": len(plan.rooms),
        "doors": sum(len(w.doors) for w in plan.walls),
        "wall_height_m": layout.wall_height,
        "generator_version": GENERATOR_VERSIONS[family],
    }
    name = f"{family}_{int(seed):05d}"
    scene = _assemble(name, layout, meta)
    if check_connected:
        scene = _ensure_connected(scene, layout, meta)
    return scene


@dataclass
class Layout:
    """Everything a procedural scene is built from (project frame, metres)."""

    plan: Plan  # footprint, rooms, walls with doors
    columns: list[Rect]  # full-height columns (halls)
    items: list[tuple[Rect, float]]  # furniture footprints and heights
    wall_height: float  # m, 2.5-3.0


def generate_layout(family: str, seed: int) -> Layout:
    """The deterministic floor plan, columns and furniture of ``(family, seed)``."""
    if family not in FAMILIES:
        raise FalconInputError(f"unknown scene family {family!r}; accepted: {', '.join(FAMILIES)}", field="family")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise FalconInputError(f"seed must be a non-negative integer, got {seed!r}", field="seed")
    rng = np.random.default_rng([int(seed), FAMILIES.index(family), GENERATOR_VERSIONS[family]])
    wall_height = float(np.round(rng.uniform(2.5, 3.0), 2))
    plan, columns, n_items, clusters = _plan(family, rng)
    rows = _hall_rows(rng, plan, columns) if family == "hall" else []
    items = _furnish(rng, family, plan, columns, n_items, clusters, placed=rows)
    return Layout(plan, columns, items, wall_height)


def _plan(family: str, rng: np.random.Generator):
    """Plan, column rects, furniture count per room and cluster flag for a family."""
    t = WALL_THICKNESS
    if family == "home":
        n_rooms = int(rng.integers(3, 9))
        area = float(np.clip(n_rooms * rng.uniform(12.0, 24.0), 40.0, 200.0))
        aspect = rng.uniform(1.0, 1.6)
        w = np.sqrt(area * aspect)
        plan = bsp_plan(rng, _snap(w), _snap(area / w), n_rooms, min_side=2.6, door_width=float(rng.uniform(0.9, 1.1)),
                        thickness=t)
        return plan, [], lambda room_area: int(np.clip(room_area / 5.0, 1, 6)), False
    if family == "office":
        depth = _snap(rng.uniform(3.5, 5.0))
        corridor = _snap(rng.uniform(1.8, 2.4))
        area = rng.uniform(100.0, 500.0)
        length = _snap(np.clip(area / (2 * depth + corridor), 10.0, 50.0))
        plan = office_plan(rng, length, depth, corridor, (3.0, 5.0), door_width=float(rng.uniform(0.9, 1.1)), thickness=t)
        return plan, [], lambda room_area: int(np.clip(room_area / 6.0, 1, 5)), False
    area = rng.uniform(150.0, 500.0)
    aspect = rng.uniform(1.0, 1.8)
    w = np.sqrt(area * aspect)
    # Two or three halls behind ordinary doors: bottlenecks the robot and the humans share (generator 2).
    n_rooms = int(rng.integers(2, 4))
    plan = bsp_plan(rng, _snap(w), _snap(area / w), n_rooms, min_side=7.0, door_width=float(rng.uniform(0.9, 1.2)),
                    thickness=t)
    columns = []
    spacing = rng.uniform(4.0, 6.0)
    size = rng.uniform(0.4, 0.6)
    zones = plan.door_zones(DOOR_ZONE_DEPTH + 0.5, 0.5)
    for room in plan.rooms:
        xs = np.arange(room[0] + spacing, room[2] - 1.5, spacing)
        ys = np.arange(room[1] + spacing, room[3] - 1.5, spacing)
        for x in xs:
            for y in ys:
                col = (x - size / 2, y - size / 2, x + size / 2, y + size / 2)
                if not any(_overlap(col, z) for z in zones):
                    columns.append(col)
    return plan, columns, lambda room_area: int(np.clip(room_area / 25.0, 1, 10)), True


def _snap(v: float) -> float:
    return float(round(float(v) / 0.05) * 0.05)


def _overlap(a: Rect, b: Rect, gap: float = 0.0) -> bool:
    return a[0] < b[2] + gap and b[0] < a[2] + gap and a[1] < b[3] + gap and b[1] < a[3] + gap


def _hall_rows(rng, plan: Plan, columns) -> list[tuple[Rect, float]]:
    """Rows of stands with narrow aisles in every hall room, clear of doors and columns."""
    keep_clear = plan.door_zones(DOOR_ZONE_DEPTH, 0.3) + list(columns)
    return [row for room in plan.rooms for row in aisle_rows(rng, room, keep_clear, gap=FURNITURE_GAP)]


def _furnish(rng, family, plan: Plan, columns, n_items, clusters, placed=()) -> list[tuple[Rect, float]]:
    """Furniture footprints and heights, after the ``placed`` ones: ``[(rect, height), ...]``."""
    catalogue = _CATALOGUE[family]
    zones = plan.door_zones(DOOR_ZONE_DEPTH, 0.3) + plan.corridors
    placed: list[tuple[Rect, float]] = list(placed)
    blockers = [(c, 0.0) for c in columns]
    for room in plan.rooms:
        room_area = (room[2] - room[0]) * (room[3] - room[1])
        for _ in range(n_items(room_area)):
            group = _cluster(rng, room) if clusters and rng.random() < 0.5 else _item(rng, catalogue, room)
            if group is None:
                continue
            outline = _bounds([r for r, _ in group])
            if any(_overlap(outline, z) for z in zones):
                continue
            if any(_overlap(outline, r, FURNITURE_GAP) for r, _ in placed + blockers):
                continue
            placed += group
    return placed


def _item(rng, catalogue, room: Rect, attempts: int = 8):
    """One catalogue item in ``room``: against a wall, or free-standing with a gap to the walls."""
    for _ in range(attempts):
        _, wr, dr, hr, on_wall = catalogue[rng.integers(len(catalogue))]
        w, d, h = rng.uniform(*wr), rng.uniform(*dr), rng.uniform(*hr)
        x0, y0, x1, y1 = room
        if on_wall:
            side = rng.integers(4)
            if side >= 2:
                w, d = d, w  # against an east/west wall: long side along y
            if w > x1 - x0 - 0.2 or d > y1 - y0 - 0.2:
                continue
            if side == 0:
                rx, ry = rng.uniform(x0, x1 - w), y0
            elif side == 1:
                rx, ry = rng.uniform(x0, x1 - w), y1 - d
            elif side == 2:
                rx, ry = x0, rng.uniform(y0, y1 - d)
            else:
                rx, ry = x1 - w, rng.uniform(y0, y1 - d)
        else:
            if rng.random() < 0.5:
                w, d = d, w
            lo_x, hi_x = x0 + FURNITURE_GAP, x1 - FURNITURE_GAP - w
            lo_y, hi_y = y0 + FURNITURE_GAP, y1 - FURNITURE_GAP - d
            if hi_x <= lo_x or hi_y <= lo_y:
                continue
            rx, ry = rng.uniform(lo_x, hi_x), rng.uniform(lo_y, hi_y)
        return [((float(rx), float(ry), float(rx + w), float(ry + d)), float(h))]
    return None


def _cluster(rng, room: Rect):
    """A table with 2-6 chairs (0.45 m boxes) around it, free-standing."""
    tw, td = rng.uniform(1.2, 2.2), rng.uniform(0.8, 1.1)
    chair, gap = 0.45, 0.1
    span_x, span_y = tw + 2 * (chair + gap), td + 2 * (chair + gap)
    lo_x, hi_x = room[0] + FURNITURE_GAP, room[2] - FURNITURE_GAP - span_x
    lo_y, hi_y = room[1] + FURNITURE_GAP, room[3] - FURNITURE_GAP - span_y
    if hi_x <= lo_x or hi_y <= lo_y:
        return None
    ox, oy = rng.uniform(lo_x, hi_x), rng.uniform(lo_y, hi_y)
    tx0, ty0 = ox + chair + gap, oy + chair + gap
    group = [((tx0, ty0, tx0 + tw, ty0 + td), float(rng.uniform(0.72, 0.78)))]
    n_side = int(rng.integers(1, 4))
    for k in range(n_side):
        cx = tx0 + (k + 0.5) * tw / n_side - chair / 2
        group.append(((cx, oy, cx + chair, oy + chair), 0.45))
        group.append(((cx, ty0 + td + gap, cx + chair, ty0 + td + gap + chair), 0.45))
    return [(tuple(float(v) for v in r), h) for r, h in group]


def _bounds(rects: list[Rect]) -> Rect:
    a = np.asarray(rects)
    return (a[:, 0].min(), a[:, 1].min(), a[:, 2].max(), a[:, 3].max())


def _assemble(name, layout: Layout, meta) -> Scene:
    """Boxes of the floor, ceiling, walls, lintels, columns and furniture in the project frame."""
    plan, columns, items, wall_height = layout.plan, layout.columns, layout.items, layout.wall_height
    half_t = plan.thickness / 2
    lo, hi = [], []
    ext = (-half_t, -half_t, plan.width + half_t, plan.height + half_t)
    lo.append((ext[0], ext[1], -0.1)), hi.append((ext[2], ext[3], 0.0))  # floor slab, top at z = 0
    # The ceiling floats 1 mm above the wall tops so a ray from inside a wall meets the wall's top first.
    lo.append((ext[0], ext[1], wall_height + 1e-3)), hi.append((ext[2], ext[3], wall_height + 0.1))
    for w in plan.walls:
        for piece in w.pieces(half_t):
            r = w.rect(piece, half_t)
            lo.append((r[0], r[1], 0.0)), hi.append((r[2], r[3], wall_height))
        for d in w.doors:
            r = w.rect(d, half_t)
            lo.append((r[0], r[1], DOOR_HEIGHT)), hi.append((r[2], r[3], wall_height))
    for c in columns:
        lo.append((c[0], c[1], 0.0)), hi.append((c[2], c[3], wall_height))
    for r, h in items:
        lo.append((r[0], r[1], 0.0)), hi.append((r[2], r[3], h))
    mesh = boxes_mesh(np.asarray(lo), np.asarray(hi))
    meta = dict(meta, furniture=len(items), columns=len(columns), triangles=len(mesh.faces))
    return Scene(mesh=mesh, name=name, source=None, to_project=frame_transform("y"), meta=meta)


def _ensure_connected(scene: Scene, layout: Layout, meta) -> Scene:
    """Drop furniture beside cut-off pockets until the scene is one navigable island."""
    items = layout.items
    for _ in range(len(items) + 1):
        grid = build_navgrid(scene.mesh, cell=CHECK_CELL, robot_radius=CHECK_ROBOT_RADIUS)
        if grid.num_islands == 1:
            scene.meta["navigable_area_m2"] = round(grid.navigable_area_m2, 3)
            return scene
        main = grid.largest_island()
        pocket = (grid.islands > 0) & (grid.islands != main)
        iy, ix = np.nonzero(pocket)
        pts = grid.cell_to_world(np.stack([iy, ix], axis=-1))
        reach = CHECK_ROBOT_RADIUS + 2 * CHECK_CELL
        keep = [it for it in items if not np.any(
            (pts[:, 0] > it[0][0] - reach) & (pts[:, 0] < it[0][2] + reach)
            & (pts[:, 1] > it[0][1] - reach) & (pts[:, 1] < it[0][3] + reach))]
        if len(keep) == len(items):
            raise RuntimeError(f"procedural scene {scene.name}: {grid.num_islands} navigable islands not caused by furniture")
        log.debug("%s: removing %d furniture items that cut off pockets", scene.name, len(items) - len(keep))
        items = keep
        layout = replace(layout, items=items)
        scene = _assemble(scene.name, layout, meta)
    raise RuntimeError(f"procedural scene {scene.name} stayed disconnected")



def scene_glb_bytes(scene: Scene) -> bytes:
    """The scene as ``.glb`` bytes in its file frame (y-up for procedural scenes)."""
    mesh = scene.mesh.copy()
    mesh.apply_transform(np.linalg.inv(scene.to_project))
    return mesh.export(file_type="glb")


def export_scene(scene: Scene, out_dir) -> Path:
    """Write ``NAME.glb``, ``NAME.json`` (metadata) and Habitat's ``NAME.stage_config.json``; returns the .glb path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    glb = out_dir / f"{scene.name}.glb"
    write_bytes(glb, scene_glb_bytes(scene))
    write_bytes(out_dir / f"{scene.name}.json", (json.dumps(scene.meta, indent=2, sort_keys=True) + "\n").encode())
    rot = scene.to_project[:3, :3]
    scale = float(np.linalg.norm(rot[:, 0]))
    stage = {"render_asset": glb.name, "up": (rot[2] / scale).round(6).tolist(), "front": (rot[1] / scale).round(6).tolist(),
             "scale": [scale] * 3}
    write_bytes(out_dir / f"{scene.name}.stage_config.json", (json.dumps(stage, indent=2) + "\n").encode())
    return glb

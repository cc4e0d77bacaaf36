"""Floor plans for procedural scenes: rooms, walls and doors (2-D, metres).

A plan is a rectangular footprint ``[0, W] x [0, H]`` cut into rooms by
axis-aligned walls (centred on their line, ``thickness`` thick) with door
openings. Every plan is connected by construction:

- ``home``/``hall``: binary space partition; each split wall gets one door, so
  the two halves (each connected by induction) join through it. The door is
  put in the largest stretch of the wall between T-junctions of later splits.
- ``office``: a corridor along the long axis (and a cross corridor in long
  offices); every room has a door onto a corridor.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

Rect = tuple[float, float, float, float]  # x0, y0, x1, y1


@dataclass
class Wall:
    """A straight wall: ``axis`` 0 runs along x at ``y = c``; 1 runs along y at ``x = c``."""

    axis: int
    c: float
    a: float  # start along the wall (m)
    b: float  # end along the wall (m)
    doors: list[tuple[float, float]] = field(default_factory=list)  # openings (along-wall intervals)

    def pieces(self, half_t: float) -> list[tuple[float, float]]:
        """Solid stretches ``[a - half_t, b + half_t]`` minus the door openings."""
        out, start = [], self.a - half_t
        for d0, d1 in sorted(self.doors):
            if d0 > start:
                out.append((start, d0))
            start = d1
        if self.b + half_t > start:
            out.append((start, self.b + half_t))
        return out

    def rect(self, along: tuple[float, float], half_t: float) -> Rect:
        """Footprint of a stretch of this wall."""
        if self.axis == 0:
            return (along[0], self.c - half_t, along[1], self.c + half_t)
        return (self.c - half_t, along[0], self.c + half_t, along[1])


@dataclass
class Plan:
    """Footprint, rooms (interior rectangles, between wall faces) and walls."""

    width: float
    height: float
    thickness: float
    rooms: list[Rect]
    walls: list[Wall]
    corridors: list[Rect] = field(default_factory=list)  # rooms that must stay free of furniture

    @property
    def area_m2(self) -> float:
        """Gross floor area of the footprint."""
        return self.width * self.height

    def door_zones(self, depth: float, extra: float) -> list[Rect]:
        """Rectangles in front of and behind every door that furniture must keep clear."""
        zones = []
        for w in self.walls:
            for d0, d1 in w.doors:
                lo, hi = d0 - extra, d1 + extra
                zones.append((lo, w.c - depth, hi, w.c + depth) if w.axis == 0 else (w.c - depth, lo, w.c + depth, hi))
        return zones


def _outer_walls(width: float, height: float) -> list[Wall]:
    return [Wall(0, 0.0, 0.0, width), Wall(0, height, 0.0, width), Wall(1, 0.0, 0.0, height), Wall(1, width, 0.0, height)]


def _shrink(r: Rect, half_t: float) -> Rect:
    return (r[0] + half_t, r[1] + half_t, r[2] - half_t, r[3] - half_t)


def bsp_plan(rng: np.random.Generator, width: float, height: float, n_rooms: int, min_side: float,
             door_width: float, thickness: float) -> Plan:
    """Cut the footprint into ``n_rooms`` rooms (each side >= ``min_side``), one door per cut."""
    leaves: list[Rect] = [(0.0, 0.0, width, height)]
    cuts: list[Wall] = []
    while len(leaves) < n_rooms:
        # Split the largest leaf that can still be split, across its longer side.
        order = sorted(range(len(leaves)), key=lambda i: -(leaves[i][2] - leaves[i][0]) * (leaves[i][3] - leaves[i][1]))
        for i in order:
            x0, y0, x1, y1 = leaves[i]
            axis = 1 if (x1 - x0) >= (y1 - y0) else 0  # wall along y cuts x
            lo, hi = (x0, x1) if axis == 1 else (y0, y1)
            if hi - lo >= 2 * min_side:
                break
        else:
            break  # nothing splittable: fewer rooms than asked (footprint too small)
        cut = float(rng.uniform(lo + min_side, hi - min_side))
        cut = round(cut / 0.05) * 0.05  # on the 5 cm grid, so walls meet cleanly
        leaves.pop(i)
        if axis == 1:
            leaves += [(x0, y0, cut, y1), (cut, y0, x1, y1)]
            cuts.append(Wall(1, cut, y0, y1))
        else:
            leaves += [(x0, y0, x1, cut), (x0, cut, x1, y1)]
            cuts.append(Wall(0, cut, x0, x1))
    for w in cuts:
        _add_door(rng, w, cuts, door_width, thickness)
    half_t = thickness / 2
    return Plan(width, height, thickness, [_shrink(r, half_t) for r in leaves], _outer_walls(width, height) + cuts)


def _add_door(rng: np.random.Generator, wall: Wall, walls: list[Wall], door_width: float, thickness: float) -> None:
    """Put a door in the longest stretch of ``wall`` between junctions with perpendicular walls."""
    stops = [wall.a, wall.b]
    for v in walls:
        if v.axis != wall.axis and wall.a < v.c < wall.b and (abs(v.a - wall.c) < 1e-6 or abs(v.b - wall.c) < 1e-6):
            stops.append(v.c)
    stops = np.sort(np.asarray(stops))
    gaps = np.diff(stops)
    margin = thickness / 2 + 0.1  # keep the door off the junction's wall faces
    ok = np.flatnonzero(gaps >= door_width + 2 * margin)
    if len(ok) == 0:
        raise RuntimeError(f"no room for a {door_width} m door on wall {wall}")  # min_side guarantees one
    k = ok[rng.integers(len(ok))]
    d0 = float(rng.uniform(stops[k] + margin, stops[k + 1] - margin - door_width))
    wall.doors.append((d0, d0 + door_width))


def office_plan(rng: np.random.Generator, length: float, depth: float, corridor: float, room_len: tuple[float, float],
                door_width: float, thickness: float) -> Plan:
    """Rooms of depth ``depth`` on both sides of a corridor along x; a cross corridor if long."""
    height = 2 * depth + corridor
    y_lo, y_hi = depth, depth + corridor  # corridor walls
    walls = _outer_walls(length, height)
    cross = None
    if length > 24.0:
        cx = float(rng.uniform(0.4, 0.6) * length)
        cross = (round(cx / 0.05) * 0.05, round((cx + corridor) / 0.05) * 0.05)
    south, north = Wall(0, y_lo, 0.0, length), Wall(0, y_hi, 0.0, length)
    rooms: list[Rect] = []
    half_t = thickness / 2
    segments = [(0.0, length)] if cross is None else [(0.0, cross[0]), (cross[1], length)]
    for side_wall, (ry0, ry1) in ((south, (0.0, y_lo)), (north, (y_hi, height))):
        if cross is not None:  # the cross corridor opens the side wall
            side_wall.doors.append((cross[0] + half_t, cross[1] - half_t))
        for s0, s1 in segments:
            n = max(1, int(round((s1 - s0) / rng.uniform(*room_len))))
            edges = np.round(np.linspace(s0, s1, n + 1) / 0.05) * 0.05
            for e0, e1 in zip(edges[:-1], edges[1:]):
                rooms.append(_shrink((float(e0), ry0, float(e1), ry1), half_t))
                d0 = float(rng.uniform(e0 + half_t + 0.2, e1 - half_t - 0.2 - door_width))
                side_wall.doors.append((d0, d0 + door_width))
            for e in edges:
                if s0 < e < s1 or (cross is not None and e in (cross[0], cross[1])):
                    walls.append(Wall(1, float(e), ry0, ry1))
    walls += [south, north]
    corridors = [_shrink((0.0, y_lo, length, y_hi), half_t)]
    if cross is not None:
        corridors += [_shrink((cross[0], 0.0, cross[1], height), half_t)]
    return Plan(length, height, thickness, rooms, walls, corridors)

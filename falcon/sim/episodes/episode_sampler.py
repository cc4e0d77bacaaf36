"""Seeded episode generation on a navigation grid (SPEC §10, humans per SPEC §3).

Robot start and goal lie on one navigable island with a geodesic distance in
``[min_geodesic, max_geodesic]``; a share ``hard_share`` of the episodes (exactly
``round(share * num)`` of them, at random positions) must also be winding:
geodesic / Euclidean >= ``hard_ratio``. The start yaw is uniform. The number
of humans comes from :mod:`falcon.sim.crowd.population` by the area of the robot's
island (the area the humans share with it); each human gets a start and two
goals on that island, away from obstacles by its radius plus a margin, starts
away from the robot's start and from each other, and a speed drawn from
U(0.8, 1.2) x robot speed. The same generator state gives the same episodes.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from falcon.sim.episodes.episodes import HUMAN_SPEED_RANGE, Episode, default_human_attention
from falcon.sim.episodes.records import DEFAULT_GOAL_RADIUS, HUMAN_SPEED_LIMITS
from falcon.sim.crowd.population import PopulationBins, humans_for_area
from falcon.errors import FalconInputError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class EpisodeSamplerConfig:
    """What makes a valid episode; defaults follow SPEC §3/§10."""

    min_geodesic: float = 3.0  # m, shortest start-goal geodesic distance
    max_geodesic: float = 12.0  # m, longest start-goal geodesic distance
    hard_ratio: float = 1.1  # geodesic / Euclidean of a winding ("hard") episode
    hard_share: float = 0.3  # share of episodes that must be winding, in [0, 1]
    goal_radius: float = DEFAULT_GOAL_RADIUS  # m, written as the goal's radius (the success distance)
    human_clearance: float = 0.35  # m from obstacles to a human waypoint (human radius 0.3 + margin)
    human_start_gap: float = 1.0  # m, least distance of a human's start from the robot's start
    human_separation: float = 0.7  # m, least distance between two humans' starts (> 2 x 0.3)
    human_leg: float = 1.0  # m, least distance between a human's consecutive waypoints
    robot_speed: float = 1.0  # m/s, human speeds are U(0.8, 1.2) x this
    population: PopulationBins = field(default_factory=PopulationBins)  # humans per navigable area
    attempts: int = 200  # start positions tried per episode before giving up

    def __post_init__(self) -> None:
        where = "episode sampler config"
        positive = ("min_geodesic", "max_geodesic", "hard_ratio", "goal_radius", "robot_speed", "attempts")
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise FalconInputError(f"must be a positive number, got {v!r}", path=where, field=name)
        for name in ("human_clearance", "human_start_gap", "human_separation", "human_leg"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise FalconInputError(f"must be a number >= 0 (m), got {v!r}", path=where, field=name)
        if self.min_geodesic > self.max_geodesic:
            raise FalconInputError(f"must be <= max_geodesic ({self.max_geodesic} m), got {self.min_geodesic}",
                                   path=where, field="min_geodesic")
        if not 0.0 <= self.hard_share <= 1.0:
            raise FalconInputError(f"must be in [0, 1], got {self.hard_share}", path=where, field="hard_share")
        if self.robot_speed * HUMAN_SPEED_RANGE[1] > HUMAN_SPEED_LIMITS[1]:  # else the loader refuses the file
            raise FalconInputError(
                f"must be <= {HUMAN_SPEED_LIMITS[1] / HUMAN_SPEED_RANGE[1]:g} m/s, got {self.robot_speed}: human speeds "
                f"are up to {HUMAN_SPEED_RANGE[1]} x this and episode files accept at most {HUMAN_SPEED_LIMITS[1]} m/s",
                path=where, field="robot_speed")
        if self.hard_ratio < 1.0:
            raise FalconInputError(f"must be >= 1 (geodesic >= Euclidean), got {self.hard_ratio}", path=where,
                                   field="hard_ratio")


def sample_episodes(grid, scene_id: str, num: int, rng: np.random.Generator,
                    cfg: EpisodeSamplerConfig | None = None, id_start: int = 0) -> list[Episode]:
    """``num`` episodes on ``grid`` (a NavGrid), ids ``str(id_start + k)``.

    Raises :class:`FalconInputError` naming the scene when it has no start-goal
    pair in the geodesic range.
    """
    cfg = cfg or EpisodeSamplerConfig()
    hard = np.zeros(num, dtype=bool)
    hard[: round(cfg.hard_share * num)] = True
    hard = rng.permutation(hard)
    centres = grid.cell_to_world(np.stack(np.indices(grid.shape), axis=-1))  # (ny, nx, 2)
    episodes, short_of_hard = [], 0
    for k in range(num):
        pair = _start_goal(grid, centres, rng, cfg, hard[k])
        if pair is None and hard[k]:
            short_of_hard += 1
            pair = _start_goal(grid, centres, rng, cfg, False)
        if pair is None:
            raise FalconInputError(
                f"found no start-goal pair with a geodesic distance in [{cfg.min_geodesic}, {cfg.max_geodesic}] m in "
                f"{cfg.attempts} tries (navigable area {grid.navigable_area_m2:.1f} m²); lower min_geodesic or use a "
                "larger scene", path=scene_id, field="min_geodesic")
        start, goal, geodesic, island = pair
        waypoints = _human_waypoints(grid, rng, cfg, island, start)
        legs = waypoints[:, 1] - waypoints[:, 0]
        episodes.append(Episode(
            episode_id=str(id_start + k),
            scene_id=scene_id,
            start=start,
            start_yaw=float(rng.uniform(-math.pi, math.pi)),
            goal=goal,
            geodesic_distance=geodesic,
            human_waypoints=waypoints,
            human_start_yaw=np.arctan2(legs[:, 1], legs[:, 0]),
            human_speeds=rng.uniform(*HUMAN_SPEED_RANGE, size=len(waypoints)) * cfg.robot_speed,
            floor_z=float(grid.floor_z),
            goal_radius=cfg.goal_radius,
            # recorded in the file (env.distracted_fraction reads it); the value a file without it derives
            human_attention=default_human_attention(str(id_start + k), len(waypoints)),
        ))
    if short_of_hard:
        log.warning("%s: %d of %d episodes could not be made winding (geodesic/Euclidean >= %.2f)",
                    scene_id, short_of_hard, hard.sum(), cfg.hard_ratio)
    return episodes


def _start_goal(grid, centres, rng, cfg: EpisodeSamplerConfig, hard: bool):
    """(start, goal, geodesic, island) or None after ``cfg.attempts`` tries."""
    for _ in range(cfg.attempts):
        start = grid.sample_navigable(rng, 1)[0]
        island = int(grid.island_of(start))
        if grid.island_areas[island] < 0.5 * cfg.min_geodesic**2 / math.pi:
            continue  # an island this small holds no pair that far apart (cheap skip before fast marching)
        geo = grid.geodesic_field(start)
        ok = np.isfinite(geo) & (geo >= cfg.min_geodesic) & (geo <= cfg.max_geodesic)
        if hard:
            ok &= geo >= cfg.hard_ratio * np.linalg.norm(centres - start, axis=-1)
        cells = np.flatnonzero(ok)
        if len(cells) == 0:
            continue
        iy, ix = np.unravel_index(cells[rng.integers(len(cells))], grid.shape)
        # Anywhere in the chosen cell, so goals are not quantised to cell centres.
        goal = grid.origin + (np.array([ix, iy]) + rng.random(2)) * grid.cell
        return start, goal, float(geo[iy, ix]), island
    return None


def _human_waypoints(grid, rng, cfg: EpisodeSamplerConfig, island: int, robot_start: np.ndarray) -> np.ndarray:
    """(n, 3, 2) start, goal 1, goal 2 per human; humans that find no room are left out (logged)."""
    n = humans_for_area(float(grid.island_areas[island]), cfg.population, rng)
    try:
        pool = grid.sample_navigable(rng, 256, clearance=cfg.human_clearance, island=island)
    except ValueError:
        log.warning("island %d has no cell %.2f m from obstacles: no humans", island, cfg.human_clearance)
        return np.zeros((0, 3, 2))
    out = []
    for _ in range(n):
        ok = np.linalg.norm(pool - robot_start, axis=-1) >= cfg.human_start_gap
        for other in out:
            ok &= np.linalg.norm(pool - other[0], axis=-1) >= cfg.human_separation
        if not ok.any():
            break
        points = [pool[rng.choice(np.flatnonzero(ok))]]
        for _goal in range(2):
            far = np.flatnonzero(np.linalg.norm(pool - points[-1], axis=-1) >= cfg.human_leg)
            if len(far) == 0:
                break
            points.append(pool[rng.choice(far)])
        if len(points) < 3:
            break
        out.append(np.stack(points))
    if len(out) < n:
        log.warning("island %d (%.1f m²): room for %d of %d humans", island, grid.island_areas[island], len(out), n)
    return np.asarray(out, dtype=np.float64).reshape(-1, 3, 2)

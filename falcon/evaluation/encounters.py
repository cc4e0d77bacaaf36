"""Classic robot-human encounters of an episode (the paper's Fig. 4), from recorded tracks.

For every human, the encounter is taken at the step of closest approach, when
that distance is below ``radius``. The relative heading there, between the
robot's heading and the human's walking direction (over ``window`` steps either
side), names it:

- ``following``: the same direction (within ``parallel_deg``) with the human
  ahead of the robot (the robot follows a person);
- ``frontal``: opposite directions (within ``parallel_deg`` of 180°), the
  human coming toward the robot (a frontal approach);
- ``intersection``: anything in between (paths crossing).

Humans standing still (slower than ``min_speed``) and a human overtaking the
robot from behind make no encounter of these kinds.

>>> import numpy as np
>>> t = np.arange(20) * 0.25
>>> robot = np.stack([t, np.zeros(20), np.zeros(20)], -1)                 # along +x at 1 m/s
>>> human = np.stack([6.0 - t, np.full(20, 0.8)], -1)[:, None, :]        # along -x, 0.8 m aside
>>> [e.kind for e in find_encounters(robot, human, np.ones((20, 1), bool), dt=0.25)]
['frontal']
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

KINDS = ("following", "intersection", "frontal")


@dataclass(frozen=True)
class Encounter:
    """One robot-human encounter of an episode."""

    kind: str  # following | intersection | frontal
    human: int  # human slot
    step: int  # step of closest approach
    distance: float  # m, centre distance at that step
    relative_heading_deg: float  # angle between the robot's heading and the human's walking direction


def find_encounters(robot: np.ndarray, humans: np.ndarray, mask: np.ndarray, dt: float = 0.25, radius: float = 2.0,
                    parallel_deg: float = 45.0, window: int = 2, min_speed: float = 0.2) -> list[Encounter]:
    """The encounters in one episode's tracks.

    ``robot`` ``(T, 3)`` world x, y, yaw; ``humans`` ``(T, M, 2)``; ``mask`` ``(T, M)``;
    ``dt`` s per step; ``radius`` m; ``parallel_deg`` degrees; ``min_speed`` m/s.
    """
    robot = np.asarray(robot, dtype=np.float64)
    humans = np.asarray(humans, dtype=np.float64)
    mask = np.asarray(mask, dtype=bool)
    steps = len(robot)
    out = []
    for h in range(humans.shape[1]):
        present = mask[:, h]
        if not present.any():
            continue
        d = np.where(present, np.linalg.norm(humans[:, h] - robot[:, :2], axis=-1), np.inf)
        t = int(np.argmin(d))
        if not d[t] < radius:
            continue
        a, b = max(t - window, 0), min(t + window, steps - 1)
        walk = humans[b, h] - humans[a, h]
        if b == a or np.linalg.norm(walk) / ((b - a) * dt) < min_speed:
            continue
        heading = np.array([np.cos(robot[t, 2]), np.sin(robot[t, 2])])
        cos = float(np.clip(walk @ heading / np.linalg.norm(walk), -1.0, 1.0))
        angle = float(np.degrees(np.arccos(cos)))
        ahead = (humans[a, h] - robot[a, :2]) @ heading > 0  # where the human was as the encounter began
        if angle <= parallel_deg:
            if not ahead:
                continue  # overtaken from behind
            kind = "following"
        elif angle >= 180.0 - parallel_deg:
            if not ahead:
                continue  # walking away behind the robot
            kind = "frontal"
        else:
            kind = "intersection"
        out.append(Encounter(kind, h, t, float(d[t]), angle))
    return out

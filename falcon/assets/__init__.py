"""Data files shipped inside the package (see ``scenes/README.md`` for their origin and licence).

``SCENES``: Habitat-sim's test scenes (``chair.glb``, ``simple_room.glb``,
``stage_floor1.glb``) and the Skokloster castle top-down map
(``skokloster-castle_topdown_islands.npy``) that the built-in
``social-proc-hall`` test split adds as a scene.
"""

from __future__ import annotations

from pathlib import Path

SCENES = Path(__file__).resolve().parent / "scenes"

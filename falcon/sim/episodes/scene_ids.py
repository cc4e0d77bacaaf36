"""Where an episode's ``scene_id`` points: a file inside the scenes folder, never outside it.

``scene_id`` is the scene file's path relative to the scenes folder (Habitat
writes it so). An episode file may come from anywhere, so every place that
turns a ``scene_id`` into a path goes through :func:`scene_path`: it resolves
the path's ``..`` components (lexically) and refuses one that would leave the
folder before anything is opened. Symbolic links inside the folder are the
user's own and are followed (Habitat's ``data/scene_datasets/hm3d`` is often a
link to another disk); an episode file cannot create one.

>>> from pathlib import Path
>>> scene_path(Path("/falcon-example/scenes"), "home/home_00000.glb").as_posix()
'/falcon-example/scenes/home/home_00000.glb'
>>> scene_path(Path("/falcon-example/scenes"), "../outside/x.glb")
Traceback (most recent call last):
...
falcon.errors.FalconInputError: field 'scene_id': scene_id '../outside/x.glb' resolves to /falcon-example/outside/x.glb, outside the scenes folder; accepted: a path relative to the scenes folder (env.scenes_dir = /falcon-example/scenes), inside it
"""

from __future__ import annotations

import os
from pathlib import Path

from falcon.errors import FalconInputError

ACCEPTED = "a path relative to the scenes folder (env.scenes_dir = {root}), inside it"


def scene_id_problem(scenes_dir: Path, scene_id: str) -> str | None:
    """Why ``scene_id`` cannot name a file inside ``scenes_dir``, or None when it can."""
    if not scene_id:
        return "is empty"
    # NUL makes the OS calls raise; a newline would break the one-line error
    if any(ord(c) < 32 or ord(c) == 127 for c in scene_id):
        return "contains a control character"
    if Path(scene_id).is_absolute():
        return "is an absolute path"
    root = Path(os.path.abspath(scenes_dir))
    target = Path(os.path.normpath(root / scene_id))
    if not target.is_relative_to(root):
        return f"resolves to {target}, outside the scenes folder"
    return None


def scene_path(scenes_dir, scene_id: str, *, source=None, where: str = "") -> Path:
    """The path of the scene file ``scene_id`` under ``scenes_dir`` (not checked to exist).

    Raises :class:`FalconInputError` (field ``scene_id``; ``source``: the episode
    file, ``where``: a prefix such as the episode) when the path is absolute, has
    control characters or its ``..`` components lead outside ``scenes_dir``.
    """
    problem = scene_id_problem(Path(scenes_dir), scene_id)
    if problem is not None:
        raise FalconInputError(f"{where}scene_id {scene_id!r} {problem}; accepted: "
                               + ACCEPTED.format(root=scenes_dir), path=source, field="scene_id")
    return Path(scenes_dir) / scene_id

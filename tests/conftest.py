"""Shared fixtures: the real test scenes shipped in the package (falcon/assets/scenes)."""

from __future__ import annotations

from pathlib import Path

import pytest

from falcon.assets import SCENES

# tiny_world / tiny_data_dir (a session-wide tiny dataset) and the hand-made rooms, for env tests.
pytest_plugins = ["env_fixtures"]


@pytest.fixture(scope="session")
def shared_scenes() -> Path:
    """Habitat-sim's test scenes and the castle map (the name predates their move into the package)."""
    if not SCENES.is_dir():
        pytest.fail(f"the real test scenes are missing: expected {SCENES} (falcon/assets/scenes in the repository)")
    return SCENES

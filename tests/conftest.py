"""Shared fixtures: the real test scenes in ../shared/scenes."""

from __future__ import annotations

from pathlib import Path

import pytest

# tiny_world / tiny_data_dir (a session-wide tiny dataset) and the hand-made rooms, for env tests.
pytest_plugins = ["env_fixtures"]

REPO = Path(__file__).resolve().parents[1]
SHARED_SCENES = REPO.parent / "shared" / "scenes"


@pytest.fixture(scope="session")
def shared_scenes() -> Path:
    if not SHARED_SCENES.is_dir():
        pytest.fail(f"the real test scenes are missing: expected {SHARED_SCENES} (../shared/scenes beside the clone)")
    return SHARED_SCENES

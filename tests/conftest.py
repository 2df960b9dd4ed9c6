"""Shared fixtures: where the read-only reference data lives."""

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def shared_dir() -> Path:
    return Path(os.environ.get("WORKBENCH_SHARED", ROOT.parent / "shared"))


@pytest.fixture(scope="session")
def shared() -> Path:
    """``../shared`` (or ``$WORKBENCH_SHARED``); tests skip when it is absent."""
    path = shared_dir()
    if not (path / "reference").is_dir():
        pytest.skip(f"reference data not found at {path} (set WORKBENCH_SHARED)")
    return path


@pytest.fixture(scope="session")
def caltag_ref(shared) -> Path:
    return shared / "reference" / "caltag-original"

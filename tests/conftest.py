"""Shared fixtures: data are resolved relative to this file, never the working directory."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
MEASURED = REPO / "datasets" / "measured"


@pytest.fixture
def measured_dir() -> Path:
    """The shared measured tables as copied into the repository."""
    return MEASURED


@pytest.fixture
def measured_copy(tmp_path: Path) -> Path:
    """A writable copy of the measured tables, for tests that alter them."""
    dst = tmp_path / "measured"
    shutil.copytree(MEASURED, dst)
    return dst

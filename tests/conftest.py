"""Shared fixtures: data are resolved relative to this file, never the working directory."""

from __future__ import annotations

import re
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest
import tomli_w

REPO = Path(__file__).resolve().parents[1]
MEASURED = REPO / "datasets" / "measured"
#: Sweep specs sized for tests (seconds, a handful of samples): not useful as datasets.
TINY_SPECS = Path(__file__).resolve().parent / "data" / "specs"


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


def tiny_spec_text(name: str, **top: object) -> str:
    """TOML text of ``tests/data/specs/<name>.toml`` with top-level keys replaced.

    A value of None removes the key (e.g. ``samples=None`` for a grid sweep).
    """
    text = (TINY_SPECS / f"{name}.toml").read_text(encoding="utf-8")
    cut = text.find("\n[") + 1 or len(text)  # top-level keys come before the first table
    head, tables = text[:cut], text[cut:]
    for key, value in top.items():
        line = re.compile(rf"^{re.escape(key)} = .*\n", re.MULTILINE)
        if not line.search(head):
            raise KeyError(f"{name}.toml has no top-level key {key!r}")
        new = "" if value is None else tomli_w.dumps({key: value})
        head = line.sub(lambda _m, new=new: new, head, count=1)
    return head + tables


@pytest.fixture(scope="session")
def tiny_spec() -> Callable[..., str]:
    """``tiny_spec(name, **top)``: text of a test-sized sweep spec (see :func:`tiny_spec_text`)."""
    return tiny_spec_text


@pytest.fixture(scope="session")
def generate_quietly() -> Callable[..., object]:
    """``generate_quietly(spec, path)``: a dataset job run serially, without progress or log."""
    from rom.sweeps import runner

    def run(spec: object, path: Path) -> object:
        return runner.generate(spec, path, workers=0, progress=False, log=lambda m: None)

    return run

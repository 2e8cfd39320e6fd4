"""The notebooks (jupytext percent scripts) run at smoke size, in order, as a reader would."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("[0-9][0-9]_*.py"))


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    return tmp_path_factory.mktemp("notebooks")


@pytest.mark.parametrize("nb", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs(nb, out):
    env = {
        **os.environ,
        "SHAFTROM_SMOKE": "1",
        "SHAFTROM_NOTEBOOK_OUT": str(out),
        "MPLBACKEND": "Agg",
    }
    proc = subprocess.run(
        [sys.executable, str(nb)], env=env, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]

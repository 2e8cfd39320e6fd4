"""The OpenMP wait setting: none at import, set before the first multi-threaded run, user's wins."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from dem_core.openmp import SPIN_COUNT, USER_SETTINGS, set_default_wait_policy

REPO = Path(__file__).resolve().parents[2]

_CHILD = """
import json, os
def gomp_loaded():
    with open("/proc/self/maps") as f:
        return any("libgomp" in line for line in f)
import numpy as np
import dem_core as dc
import numba
out = {"env_after_import": os.environ.get("GOMP_SPINCOUNT"), "gomp_at_import": gomp_loaded()}
law = dc.ContactParameters(friction=0.5, collision_time_s=2e-4, restitution=0.5)
x = np.stack(np.meshgrid(*[np.arange(0.005, 0.05, 0.0105)] * 3), -1).reshape(-1, 3)
sim = dc.Simulation(radius_m=np.full(len(x), 0.005), density_kg_m3=2500.0, positions_m=x,
                    contact_pp=law, contact_pw=law, numerics=dc.Numerics(threads=2))
out["gomp_before_run"] = gomp_loaded()
sim.run(5)
out["env_after_run"] = os.environ.get("GOMP_SPINCOUNT")
out["gomp_after_run"] = gomp_loaded()
out["layer"] = numba.threading_layer()
print(json.dumps(out))
"""


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc/self/maps")
def test_spin_count_is_set_before_the_first_parallel_run_and_not_at_import() -> None:
    env = {k: v for k, v in os.environ.items() if k not in USER_SETTINGS}
    env["NUMBA_NUM_THREADS"] = "2"
    command = [sys.executable, "-c", _CHILD]
    run = subprocess.run(command, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout.strip().splitlines()[-1])
    assert out["env_after_import"] is None  # importing the engine changes no environment
    assert out["env_after_run"] == str(SPIN_COUNT)
    if out["layer"] != "omp":
        pytest.skip(f"numba runs its {out['layer']} threading layer, not OpenMP")
    # libgomp reads the variable when it is loaded: that happened at the run, after it was set
    assert not out["gomp_at_import"] and not out["gomp_before_run"] and out["gomp_after_run"]


@pytest.mark.parametrize(
    "name, value", [("GOMP_SPINCOUNT", "3000"), ("OMP_WAIT_POLICY", "passive")]
)
def test_a_user_setting_wins(monkeypatch, name, value) -> None:
    for other in USER_SETTINGS:
        monkeypatch.delenv(other, raising=False)
    monkeypatch.setenv(name, value)
    assert set_default_wait_policy() is False
    assert os.environ[name] == value
    assert os.environ.get("GOMP_SPINCOUNT") == (value if name == "GOMP_SPINCOUNT" else None)


def test_without_a_user_setting_the_spin_count_is_set(monkeypatch) -> None:
    for name in USER_SETTINGS:
        monkeypatch.delenv(name, raising=False)
    assert set_default_wait_policy() is True
    assert os.environ["GOMP_SPINCOUNT"] == str(SPIN_COUNT)

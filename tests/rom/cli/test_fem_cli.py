"""The ``fem solve`` command: outputs and bad options (exit 2)."""

from __future__ import annotations

import json

import h5py
import pytest
from click.testing import CliRunner

from rom.cli.fem import fem


@pytest.fixture(autouse=True)
def _mesh_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SHAFTROM_MESH_CACHE", str(tmp_path / "meshes"))


def test_solve_writes_summary_and_h5(tmp_path) -> None:
    out = tmp_path / "run"
    res = CliRunner().invoke(
        fem, ["solve", "--mesh-size", "0.1", "--gas-flow", "1200", "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    for key in (
        "profiles",
        "discharge_m3_s",
        "continuity_error",
        "rtd_mean_s",
        "rtd_cv",
        "tap_pressure_Pa",
        "fluidised_fraction",
        "profiles_front_plate",
        "tensile_fraction",
        "min_mean_stress_Pa",
        "iterations",
        "dofs",
        "wall_s",
    ):
        assert key in summary
    assert summary["continuity_error"] < 0.02
    q = [summary[f"rtd_p{p}_s"] for p in (10, 50, 90)]
    assert 0.0 < q[0] < q[1] < q[2] and q[0] < summary["rtd_mean_s"] < q[2]
    assert set(summary["profiles"]) == set(summary["tap_pressure_Pa"])
    assert "dp_Pa" not in summary and summary["non_finite"] == []
    assert summary["yield_pressure"] == "solved"
    with h5py.File(out / "result.h5") as h5:
        assert h5["solid/velocity_m_s"].shape[1] == 2
        assert "gas" in h5


def test_solve_with_adaptation_records_the_cycles(tmp_path) -> None:
    out = tmp_path / "run"
    res = CliRunner().invoke(
        fem, ["solve", "--mesh-size", "0.15", "--adapt", "1", "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    adaptation = summary["adaptation"]
    assert adaptation["indicator"] == "velocity_jump" and adaptation["cycles"] == 1
    assert len(adaptation["dofs"]) == 2 and adaptation["dofs"][1] > adaptation["dofs"][0]
    assert summary["dofs"] == adaptation["dofs"][-1]
    assert summary["continuity_error"] < 0.02
    with h5py.File(out / "result.h5") as h5:
        assert json.loads(h5.attrs["adaptation"])["dofs"] == adaptation["dofs"]


@pytest.mark.parametrize(
    "args",
    [
        ["--opening", "-0.1"],
        ["--opening", "0.5"],
        ["--material", "no_such_material"],
        ["--gas-flow", "-5"],
        ["--mesh-size", "0"],
        ["--yield-pressure", "janssen"],
        ["--adapt", "-1"],
        ["--adapt", "two"],
    ],
)
def test_bad_options_exit_2(tmp_path, args) -> None:
    res = CliRunner().invoke(fem, ["solve", *args, "--out", str(tmp_path / "x")])
    assert res.exit_code == 2, res.output
    assert "Error" in res.output


def test_clay_at_1200_m3_h_is_refused_naming_fluidisation(tmp_path) -> None:
    """Through the root command: one line on stderr, exit 2."""
    from rom.cli.main import cli

    res = CliRunner().invoke(
        cli,
        ["fem", "solve", "--material", "clay", "--gas-flow", "1200", "--mesh-size", "0.1",
         "--out", str(tmp_path / "x")],
    )  # fmt: skip
    assert res.exit_code == 2, res.output
    assert "fluidises" in res.output and "clay" in res.output
    assert res.output.strip().count("\n") == 0 and "Traceback" not in res.output
    assert not (tmp_path / "x" / "summary.json").exists()


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--mesh-size", "0.001"], "outside [0.005, 0.5]"),
        (["--max-dofs", "10"], "--max-dofs"),
        (["--discharge", "-1"], "--discharge"),
        (["--material", "wood_15"], "--opening and --discharge"),
    ],
)
def test_size_caps_and_operating_point_options(tmp_path, args, needle) -> None:
    res = CliRunner().invoke(fem, ["solve", *args, "--out", str(tmp_path / "x")])
    assert res.exit_code == 2, res.output
    assert needle in res.output


@pytest.mark.parametrize(
    "args", [["--mesh-size", "0.005"], ["--mesh-size", "0.05", "--max-dofs", "2000"]]
)
def test_the_unknowns_cap_is_one_line_naming_the_cap(tmp_path, args) -> None:
    from rom.cli.main import cli

    res = CliRunner().invoke(cli, ["fem", "solve", *args, "--out", str(tmp_path / "x")])
    assert res.exit_code == 2, res.output
    assert "above the cap" in res.output and "--max-dofs" in res.output
    assert res.output.strip().count("\n") == 0


def test_material_runs_at_its_own_operating_point(tmp_path) -> None:
    """wood_12 at the 60 mm opening and 1.22 dm3/s, named after the material; --discharge
    overrides the discharge."""
    out = tmp_path / "wood"
    res = CliRunner().invoke(
        fem,
        ["solve", "--material", "wood_12", "--mesh-size", "0.12", "--yield-pressure",
         "lithostatic", "--discharge", "1.0", "--out", str(out)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["case"] == "bfi_demonstrator_wood_12"
    assert summary["discharge_m3_s"] == pytest.approx(1.0e-3)
    assert set(summary["profiles_front_plate"]) == set(summary["profiles"])
    assert (
        "Coulomb walls" in summary["walls"]
        and "hopper_panel_angle_rad" in summary["assumed_geometry"]
    )
    assert (
        0.0 <= summary["tensile_fraction"] < 1.0
        and summary["min_mean_stress_Pa"] < 0.0
        or (summary["tensile_fraction"] == 0.0)
    )


def test_non_finite_statistics_are_null_and_flagged(tmp_path) -> None:
    """A statistic that is not finite (e.g. residence-time quantiles when no tracer arrives)
    is written as JSON null and its key listed in ``non_finite``, never as a number."""
    from types import SimpleNamespace

    import numpy as np

    from rom.case.defaults import demonstrator_case
    from rom.engines.fem_run import FemRun
    from rom.provenance import write_json
    from rom.reporting.files import fem_summary

    solid = SimpleNamespace(iterations=3, dofs=10, wall_s=0.1, plateau=None)
    run = FemRun(
        levels=(("level_1", 1.0),),
        x_m=np.array([0.0, 0.025]),
        profiles_m_s=np.array([[0.01, np.nan]]),
        discharge_m3_s=3e-3,
        discharge_source="operating point",
        level_flux_m3_s={"level_1": 3e-3},
        continuity_error=0.0,
        rtd_mean_s=float("inf"),
        rtd_cv=float("nan"),
        rtd_arrived_fraction=0.0,
        stagnant_fraction=0.1,
        profiles_front_plate_m_s=np.array([[0.01, np.nan]]),
        solid=solid,
    )
    summary = fem_summary(demonstrator_case(), run, "solved")
    assert {"rtd_mean_s", "rtd_cv", "rtd_p10_s"} <= set(summary["non_finite"])
    assert "continuity_error" not in summary["non_finite"]
    path = write_json(tmp_path / "s.json", summary)
    text = path.read_text()
    assert "Infinity" not in text and "NaN" not in text
    loaded = json.loads(text)
    assert loaded["rtd_mean_s"] is None and loaded["profiles"]["level_1"]["v_m_s"][1] is None

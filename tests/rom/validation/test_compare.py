"""Model versus full solver: profile differences and the FEM calibration to a reference run."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from rom.case.defaults import demonstrator_case
from rom.validation.compare import (
    WALL_FRICTION_FIELD,
    ProfileSet,
    calibrate_fem,
    compare,
    default_wall_band_m,
    fem_profiles,
    profile_rel_l2,
    with_discharge,
    with_rheology,
    write_comparison,
)

COARSE = 0.12  # mesh size [m] of the fast tests


def _set(profiles, solver="ref", q=1e-3, x=None):
    p = np.asarray(profiles, dtype=float)
    x = np.linspace(0.0, 0.575, p.shape[1]) if x is None else x
    return ProfileSet(solver=solver, level_names=tuple(f"level_{i + 1}" for i in range(len(p))),
                      level_z_m=np.linspace(2.0, 0.6, len(p)), x_m=x, profiles_m_s=p,
                      discharge_m3_s=q, rtd_mean_s=100.0, rtd_cv=0.3, half_width_m=0.6)  # fmt: skip


def test_band_errors_of_a_known_difference():
    rng = np.random.default_rng(0)
    ref = _set(rng.uniform(0.002, 0.01, (2, 24)))
    p = ref.profiles_m_s.copy()
    near = ref.x_m > 0.6 - 0.1
    p[:, near] *= 1.5  # the model is 50 % too fast near the walls only
    p[1, 3] = np.nan  # inside an internal in one solver: left out
    c = compare(ref, _set(p, "model"), wall_band_m=0.1)
    rows = {(b.level, b.band): b for b in c.bands}
    assert rows[("level_1", "centre")].rms_m_s == 0.0
    wall = rows[("level_1", "near_wall")]
    r = ref.profiles_m_s[0, near]
    assert math.isclose(wall.rms_m_s, float(np.sqrt(np.mean((0.5 * r) ** 2))), rel_tol=1e-12)
    assert math.isclose(wall.max_abs_m_s, float(np.max(0.5 * r)), rel_tol=1e-12)
    assert rows[("level_2", "all")].n_points == 23
    assert rows[("level_1", "all")].n_points == rows[("level_1", "centre")].n_points + int(
        near.sum()
    )
    assert c.rel_l2 > 0.0 and profile_rel_l2(ref, ref) == 0.0


def test_comparison_refuses_mismatched_inputs():
    ref = _set(np.ones((2, 24)))
    with pytest.raises(ValueError, match="x grids differ"):
        compare(ref, _set(np.ones((2, 24)), x=np.linspace(0, 0.5, 24)), wall_band_m=0.1)
    with pytest.raises(ValueError, match="levels differ"):
        compare(ref, _set(np.ones((3, 24))), wall_band_m=0.1)
    with pytest.raises(ValueError, match="wall band"):
        compare(ref, ref, wall_band_m=0.7)
    with pytest.raises(ValueError, match="expected"):
        _set(np.ones((2, 24)), x=np.linspace(0, 0.5, 20))
    with pytest.raises(ValueError, match="positive"):
        with_discharge(demonstrator_case(), -1.0)


def test_fem_against_itself_and_written_outputs(tmp_path):
    case = demonstrator_case()
    a = fem_profiles(case, mesh_size_m=COARSE)
    assert a.profiles_m_s.shape == (4, len(a.x_m))
    slow = fem_profiles(with_discharge(case, 0.5 * a.discharge_m3_s), mesh_size_m=COARSE)
    # the solid flow is Stokes-like in the imposed discharge: half the flux, half the velocity
    # up to the rate dependence of the Papanastasiou viscosity; the comparison must see it
    c = compare(a, slow, wall_band_m=default_wall_band_m(case))
    assert 0.3 < c.rel_l2 < 0.7
    summary = write_comparison(tmp_path, c)
    on_disk = json.loads((tmp_path / "compare.json").read_text())
    assert on_disk["profile_rel_l2"] == pytest.approx(summary["profile_rel_l2"])
    assert math.isclose(on_disk["discharge"]["rel_diff"], -0.5, rel_tol=1e-9)
    assert (tmp_path / "compare.png").stat().st_size > 1000
    assert (tmp_path / "compare.csv").read_text().count("\n") == len(c.bands) + 1


@pytest.mark.slow
@pytest.mark.parametrize("yield_pressure", ["lithostatic", "solved"])
def test_calibration_recovers_a_known_rheology(yield_pressure):
    """A FEM run with a changed regularisation and wall friction is the target: the fit finds it.
    The friction angle is identifiable with either yield pressure: the Coulomb walls carry
    mu_w sigma_n, which does not scale with sin(phi), so phi changes the ratio of wall to bulk
    strength (with the former slip-layer walls, whose traction scaled with sin(phi) too, the
    lithostatic yield pressure left phi unidentifiable)."""
    case = demonstrator_case()
    truth = with_rheology(case, papanastasiou_m_s=60.0, **{WALL_FRICTION_FIELD: math.radians(30.0)})
    target = fem_profiles(truth, mesh_size_m=COARSE, yield_pressure=yield_pressure)
    cal = calibrate_fem(case, target, parameters=("papanastasiou", "wall_friction", "friction_angle"),
                        mesh_size_m=COARSE, max_solves=40,
                        yield_pressure=yield_pressure)  # fmt: skip
    assert cal.error_before > 0.05
    assert cal.error_after < 0.2 * cal.error_before
    assert 30.0 < cal.parameters["papanastasiou"] < 120.0
    assert math.radians(25.0) < cal.parameters["wall_friction"] < math.radians(35.0)
    assert cal.not_identifiable == ()


def test_calibration_refuses_bad_requests():
    ref = _set(np.ones((4, 24)))
    with pytest.raises(ValueError, match="one of"):
        calibrate_fem(demonstrator_case(), ref, parameters=("cohesion",))
    with pytest.raises(ValueError, match="too small"):
        calibrate_fem(demonstrator_case(), ref, parameters=("wall_slip",), max_solves=6)


# ---------------------------------------------------------------------------------------------
# shaftrom compare on a tiny shaft (DEM and FEM for real)
# ---------------------------------------------------------------------------------------------


#: tests/rom/engines/test_dem_shaft.py's tiny shaft (0.5 m wide, all internals) at a 0.3 m opening
TINY_CASE = Path(__file__).resolve().parents[2] / "data" / "tiny_shaft.toml"


def _run_compare(tmp_path, *extra):
    from click.testing import CliRunner

    from rom.cli import cli

    out = tmp_path / "cmp"
    args = ["compare", "--case", str(TINY_CASE), "--coarse", "3",
            "--sim-time", "1.0", "--mesh-size", "0.04", "--no-progress", "--out", str(out),
            "--json", str(tmp_path / "s.json"), *extra]  # fmt: skip
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, res.output + repr(res.exception)
    return out, json.loads((tmp_path / "s.json").read_text()), res.output


def test_compare_cli_runs_dem_and_fem_on_one_case(tmp_path):
    out, s, text = _run_compare(tmp_path)
    assert {"profile_rel_l2", "bands", "discharge", "residence_time", "reduction"} <= set(s)
    assert s["reduction"]["coarse"] == 3.0
    assert math.isfinite(s["profile_rel_l2"]) and s["profile_rel_l2"] > 0.0
    bands = {(b["level"], b["band"]) for b in s["bands"]}
    assert {("level_1", "centre"), ("level_1", "near_wall")} <= bands
    assert s["discharge"]["dem_m3_s"] > 0.0 and s["discharge"]["fem_m3_s"] > 0.0
    assert s["provenance"]["dem"]["n_particles"] > 100
    assert (out / "compare.png").exists() and "FEM vs DEM" in text


@pytest.mark.slow
def test_compare_cli_calibrates_and_reports_a_held_out_opening(tmp_path):
    _, s, _ = _run_compare(tmp_path, "--calibrate", "--parameters", "wall_slip,papanastasiou",
                           "--max-solves", "12", "--holdout-opening-mm", "260")  # fmt: skip
    cal = s["calibration"]
    assert cal["error_after"] <= cal["error_before"]
    h = cal["holdout"]
    assert h["slide_opening_m"] == pytest.approx(0.26)
    assert math.isfinite(h["error_before"]) and math.isfinite(h["error_after"])


def test_compare_cli_refuses_bad_options(tmp_path):
    from click.testing import CliRunner

    from rom.cli import cli

    r = CliRunner().invoke(cli, ["compare", "--out", str(tmp_path), "--parameters", "cohesion"])
    assert r.exit_code != 0 and "allowed" in r.output
    r = CliRunner().invoke(cli, ["compare", "--out", str(tmp_path), "--holdout-opening-mm", "100"])
    assert r.exit_code != 0 and "needs --calibrate" in r.output

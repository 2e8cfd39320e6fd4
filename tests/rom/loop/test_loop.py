"""The measured-data loop: effects library, held-out check, detection of hidden effects.

Synthetic folders are written in the exchange format into tmp_path and read back with
load_measured; the loop is never told which effect the generator put in.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from rom.cli.loop import loop
from rom.loop import CATEGORIES, LoopSettings, library, run_measured
from rom.loop.base import ProfileTerms
from rom.loop.engine import aicc, cross_validate, fit, make_folds, predict
from rom.loop.models import (
    PressureDropModel,
    baseline_model,
    observations,
    wall_layer_pressure_gradient,
)
from rom.loop.profiles import _mean_retardation
from loop_synthetic import (
    kinematic_fd,
    write_discharge_folder,
    write_pressure_drop_folder,
    write_profile_folder,
)
from rom.measured import load_measured
from rom.physics.correlations import ergun_pressure_gradient
from rom.physics.kinematic import kinematic_shape

# ---------------------------------------------------------------------------------------------
# Library contract
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def pd_control(tmp_path_factory):
    folder = tmp_path_factory.mktemp("pd_control")
    write_pressure_drop_folder(folder, (), seed=11)
    return load_measured(folder)


@pytest.fixture(scope="module")
def prof_control(tmp_path_factory):
    folder = tmp_path_factory.mktemp("prof_control")
    write_profile_folder(folder, (), seed=11)
    return load_measured(folder)


@pytest.fixture(scope="module")
def dis_control(tmp_path_factory):
    folder = tmp_path_factory.mktemp("dis_control")
    write_discharge_folder(folder, (), seed=11)
    return load_measured(folder)


def test_every_effect_has_category_parameters_rationale_and_reference():
    effects = library()
    assert {e.category for e in effects} >= {
        "wall_channelling",
        "size_distribution",
        "particle_shape",
        "gas_counterflow",
        "particle_wear",
        "wall_friction",
        "front_back_friction",
    }
    for e in effects:
        assert e.category in CATEGORIES
        assert 1 <= len(e.parameters) <= 2
        assert e.rationale and e.apply.__doc__
        # a reference: a DOI or an author-year citation in the docstring
        assert re.search(r"doi:10\.|\(\d{4}\)|\d{4}\)", e.apply.__doc__), e.name
    assert len({(e.quantity, e.name) for e in effects}) == len(effects)


@pytest.mark.parametrize("q", ["pressure_drop", "discharge", "descent_profile"])
def test_effects_are_off_at_their_initial_values(q, pd_control, dis_control, prof_control):
    data = {"pressure_drop": pd_control, "discharge": dis_control, "descent_profile": prof_control}[
        q
    ]
    obs = observations(data, q)
    model = baseline_model(q)
    theta = np.array([p.initial for p in model.parameters(obs)])
    base = predict(model, [], obs, theta)
    effects = [e for e in library() if e.quantity == q]
    null = np.concatenate([theta] + [[p.initial for p in e.parameters] for e in effects])
    np.testing.assert_allclose(predict(model, effects, obs, null), base, rtol=1e-12)
    # and each effect changes the prediction when switched on
    for e in effects:
        on = np.concatenate([theta, [0.5 * (p.initial + p.upper) for p in e.parameters]])
        assert not np.allclose(predict(model, [e], obs, on), base, rtol=1e-6), e.name


def test_wall_layer_model_reduces_to_ergun_and_conserves_flow():
    rng = np.random.default_rng(3)
    n = 20
    u0 = rng.uniform(0.05, 2.0, n)
    d = rng.uniform(0.003, 0.02, n)
    eps = rng.uniform(0.35, 0.45, n)
    big_d = rng.uniform(0.1, 0.5, n)
    rho, mu = np.full(n, 1.2), np.full(n, 1.8e-5)
    same = wall_layer_pressure_gradient(u0, d, eps, eps, big_d, rho, mu)
    ergun = np.array(
        [float(ergun_pressure_gradient(u0[i], d[i], eps[i], 1.2, 1.8e-5)) for i in range(n)]
    )
    np.testing.assert_allclose(same, ergun, rtol=1e-10)
    # with a more open wall layer, the same gradient carries u0 through core + layer
    g = wall_layer_pressure_gradient(u0, d, eps, eps + 0.15, big_d, rho, mu)
    assert np.all(g < ergun)
    f_w = 1.0 - (1.0 - d / big_d) ** 2

    def u_of(grad, e):
        a = 1.75 * 1.2 * (1 - e) / (d * e**3)
        b = 150.0 * 1.8e-5 * (1 - e) ** 2 / (d**2 * e**3)
        return (-b + np.sqrt(b * b + 4 * a * grad)) / (2 * a)

    np.testing.assert_allclose((1 - f_w) * u_of(g, eps) + f_w * u_of(g, eps + 0.15), u0, rtol=1e-9)


def test_kinematic_series_matches_an_independent_finite_difference_solve():
    x = np.linspace(0.0, 0.6, 25)
    for z, b, a in ((0.6, 0.015, 0.03), (1.4, 0.04, 0.05), (2.2, 0.03, 0.02)):
        one = np.ones_like(x)
        series = kinematic_shape(x, z * one, 0.6 * one, a * one, b * one)
        np.testing.assert_allclose(series, kinematic_fd(x, z, 0.6, a, b), atol=2e-4)
        # continuity: the width mean is the outlet flux over the width
        xg = (np.arange(4000) + 0.5) * 0.6 / 4000
        g1 = np.ones_like(xg)
        assert np.mean(kinematic_shape(xg, z * g1, 0.6 * g1, a * g1, b * g1)) == pytest.approx(
            1.0, abs=1e-6
        )


def test_wall_retardation_keeps_the_flux_in_closed_form(prof_control):
    obs = observations(prof_control, "descent_profile").subset(np.arange(3))
    t = ProfileTerms(
        np.array([0.02, 0.03, 0.04]),
        np.ones(3),
        np.array([0.5, 0.3, 0.8]),
        np.array([0.05, 0.07, 0.03]),
        np.ones(3),
    )
    closed = _mean_retardation(obs, t)
    xg = (np.arange(20000) + 0.5) * 0.6 / 20000
    one = np.ones_like(xg)
    for i in range(3):
        s = kinematic_shape(
            xg,
            one * obs.inputs["z"][i],
            one * 0.6,
            one * obs.inputs["outlet_half_width"][i],
            one * t.diffusion_length[i],
        )
        g = 1.0 - t.wall_retardation[i] * np.exp(-(0.6 - xg) / t.wall_layer[i])
        assert closed[i] == pytest.approx(np.mean(s * g), rel=1e-6)


# ---------------------------------------------------------------------------------------------
# Calibration and held-out check
# ---------------------------------------------------------------------------------------------


def test_only_unmeasured_porosity_is_calibrated(pd_control):
    obs = observations(pd_control, "pressure_drop")
    names = [p.name for p in PressureDropModel().parameters(obs)]
    unmeasured = {m for m, mat in pd_control.materials.items() if mat.bulk_porosity is None}
    assert unmeasured and names == [f"porosity[{m}]" for m in unmeasured]


def test_held_out_prediction_does_not_see_the_held_out_value(pd_control):
    obs = observations(pd_control, "pressure_drop")
    model = baseline_model("pressure_drop")
    settings = LoopSettings()
    folds = make_folds(obs, settings)
    assert sorted(np.concatenate(folds)) == list(range(obs.n))
    effects = [e for e in library() if e.name == "wall_layer_porosity"]
    cv = cross_validate(model, effects, obs, folds)
    i = int(folds[0][0])
    changed = observations(pd_control, "pressure_drop")
    changed.measured[i] *= 5.0
    cv2 = cross_validate(model, effects, changed, folds)
    assert cv2[i] == pytest.approx(cv[i], rel=1e-9)
    # while the in-sample fit does see it
    assert fit(model, effects, changed).predicted[i] != pytest.approx(
        fit(model, effects, obs).predicted[i], rel=1e-6
    )


def test_aicc_refuses_more_parameters_than_the_points_support():
    assert math.isinf(aicc(1.0, n=4, k=2))
    assert aicc(1.0, n=6, k=1) < aicc(1.0, n=6, k=2)


# ---------------------------------------------------------------------------------------------
# Detection of hidden effects
# ---------------------------------------------------------------------------------------------

PRESSURE_CASES = [
    (),
    ("wall_channelling",),
    ("size_distribution",),
    ("particle_shape",),
    ("particle_wear",),
    ("wall_channelling", "size_distribution"),
]
PROFILE_CASES = [
    (),
    ("wall_friction",),
    ("size_distribution",),
    ("front_back_friction",),
    ("wall_friction", "size_distribution"),
]
DISCHARGE_CASES = [
    (),
    ("gas_counterflow",),
    ("particle_shape",),
    ("gas_counterflow", "particle_wear"),
]


def _check_detection(result, hidden):
    found = {e.category for e in result.added}
    assert found == set(hidden), [(t.round, t.name, t.cv_error, t.reason) for t in result.trials]
    if hidden:
        assert result.cv_error_after <= 0.5 * result.cv_error_before
        assert result.cv_error_after < result.cv_error_before
    else:
        assert result.cv_error_after == result.cv_error_before


@pytest.mark.parametrize("hidden", PRESSURE_CASES, ids=lambda h: "+".join(h) or "control")
def test_pressure_drop_loop_finds_the_hidden_effect(hidden, tmp_path):
    truth = write_pressure_drop_folder(tmp_path, hidden, seed=5)
    data = load_measured(tmp_path)
    assert not data.warnings()
    result = run_measured(data, ["pressure_drop"])["pressure_drop"]
    assert result.obs.n == truth.n_points
    _check_detection(result, hidden)


@pytest.mark.parametrize("hidden", DISCHARGE_CASES, ids=lambda h: "+".join(h) or "control")
def test_discharge_loop_finds_the_hidden_effect(hidden, tmp_path):
    truth = write_discharge_folder(tmp_path, hidden, seed=5)
    data = load_measured(tmp_path)
    assert not data.warnings()
    result = run_measured(data, ["discharge"])["discharge"]
    assert result.obs.n == truth.n_points
    _check_detection(result, hidden)
    if "gas_counterflow" in hidden:
        beta = result.parameters()["orifice_gradient_ratio"]
        assert beta[1] > 0.0  # an uncertainty is reported


@pytest.mark.parametrize("hidden", PROFILE_CASES, ids=lambda h: "+".join(h) or "control")
def test_profile_loop_finds_the_hidden_effect(hidden, tmp_path):
    truth = write_profile_folder(tmp_path, hidden, seed=5)
    data = load_measured(tmp_path)
    assert not data.warnings()
    result = run_measured(data, ["descent_profile"])["descent_profile"]
    assert result.obs.n == truth.n_points and result.obs.residual == "linear"
    _check_detection(result, hidden)


# ---------------------------------------------------------------------------------------------
# Shared tables and command line
# ---------------------------------------------------------------------------------------------


def test_loop_on_the_shared_tables_uses_measured_properties_as_given(measured_dir):
    data = load_measured(measured_dir)
    res = run_measured(data)
    pd_ = res["pressure_drop"]
    assert pd_.cv_scheme == "leave-one-out"
    assert pd_.baseline_fit.names == ("porosity[wood_15]",)
    assert {t.name for t in pd_.trials} | {n for n, _, _ in pd_.not_applicable} == {
        e.name for e in library() if e.quantity == "pressure_drop"
    }
    dis = res["discharge"]
    assert dis.baseline_fit.names == ("beverloo_c", "beverloo_k")
    for r in res.values():
        assert math.isfinite(r.cv_error_before) and math.isfinite(r.cv_error_after)
        assert r.cv_error_after <= r.cv_error_before


def test_cli_writes_report_and_json(tmp_path):
    folder = tmp_path / "data"
    write_discharge_folder(folder, ("gas_counterflow",), seed=2)
    out = tmp_path / "out"
    js = tmp_path / "loop.json"
    r = CliRunner().invoke(loop, [str(folder), "--out", str(out), "--json", str(js)])
    assert r.exit_code == 0, r.output
    payload = json.loads(js.read_text())
    q = payload["quantities"]["discharge"]
    for key in (
        "error_metric",
        "error_before",
        "error_after",
        "cv_error_before",
        "cv_error_after",
        "effects_added",
        "effects_tried",
    ):
        assert key in q
    assert q["effects_added"][0]["category"] == "gas_counterflow"
    assert set(q["effects_added"][0]["parameters"]) == {"orifice_gradient_ratio"}
    assert (out / "loop.md").read_text().count("gas_counterflow") >= 1
    assert (out / "discharge_residuals.png").stat().st_size > 1000


def test_cli_quantity_without_rows_is_a_usage_error(tmp_path):
    write_discharge_folder(tmp_path, (), seed=1)
    r = CliRunner().invoke(
        loop, [str(tmp_path), "--quantity", "pressure_drop", "--out", str(tmp_path / "o")]
    )
    assert r.exit_code == 2
    assert "no usable rows" in r.output


# ---------------------------------------------------------------------------------------------
# Descent profiles made by the FEM solver (tests/data/loop_fem_profiles, see
# benchmarks/make_loop_fem_fixture.py): a continuum field, not the loop's kinematic law
# ---------------------------------------------------------------------------------------------

FEM_FIXTURES = Path(__file__).resolve().parents[2] / "data" / "loop_fem_profiles"


def _fem_profile_loop(folder):
    data = load_measured(folder)
    assert not data.warnings()
    return run_measured(data, ["descent_profile"])["descent_profile"]


def _check_fem_wall_friction(wall, free):
    # the no-slip FEM data: wall friction found, held-out error at least halved
    _check_detection(wall, ("wall_friction",))
    # the FEM with freely slipping walls still has slow corners above the hopper that the
    # kinematic box lacks; the wall-friction data must need a clearly larger wall loss
    loss_wall = wall.parameters()["wall_velocity_loss"][0]
    loss_free = free.parameters().get("wall_velocity_loss", (0.0, 0.0))[0]
    assert loss_wall > loss_free + 0.1, (loss_wall, loss_free)
    assert wall.cv_error_before > free.cv_error_before


def test_profile_loop_on_fem_data_finds_wall_friction():
    wall = _fem_profile_loop(FEM_FIXTURES / "wall_friction")
    free = _fem_profile_loop(FEM_FIXTURES / "free_slip")
    assert (
        json.loads((FEM_FIXTURES / "wall_friction" / "provenance.json").read_text())[
            "wall_slip_length_m"
        ]
        < json.loads((FEM_FIXTURES / "free_slip" / "provenance.json").read_text())[
            "wall_slip_length_m"
        ]
    )
    _check_fem_wall_friction(wall, free)


@pytest.mark.slow
def test_profile_loop_on_fresh_fem_data_finds_wall_friction(tmp_path):
    from loop_synthetic import write_fem_profile_folder

    write_fem_profile_folder(tmp_path / "w", ("wall_friction",), seed=8)
    write_fem_profile_folder(tmp_path / "f", (), seed=8)
    _check_fem_wall_friction(_fem_profile_loop(tmp_path / "w"), _fem_profile_loop(tmp_path / "f"))


@pytest.mark.slow
def test_profile_loop_on_fem_data_with_the_solved_yield_pressure(tmp_path):
    """FEM data with the solved yield pressure (arching): the wall friction is still found and
    lowers the held-out error, but less than half of it goes: what remains is arching the
    kinematic baseline cannot form."""
    from loop_synthetic import write_fem_profile_folder

    write_fem_profile_folder(tmp_path / "w", ("wall_friction",), seed=8, yield_pressure="solved")
    write_fem_profile_folder(tmp_path / "f", (), seed=8, yield_pressure="solved")
    wall, free = _fem_profile_loop(tmp_path / "w"), _fem_profile_loop(tmp_path / "f")
    assert {e.category for e in wall.added} == {"wall_friction"}
    assert wall.cv_error_after < wall.cv_error_before
    loss_wall = wall.parameters()["wall_velocity_loss"][0]
    loss_free = free.parameters().get("wall_velocity_loss", (0.0, 0.0))[0]
    assert loss_wall > loss_free + 0.1, (loss_wall, loss_free)


def test_fem_profile_folder_refuses_an_unknown_yield_pressure(tmp_path):
    from loop_synthetic import write_fem_profile_folder

    with pytest.raises(ValueError, match="allowed are 'lithostatic' and 'solved'"):
        write_fem_profile_folder(tmp_path, yield_pressure="janssen")

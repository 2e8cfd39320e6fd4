"""The measured-data loop: effects library, held-out checks, detection of hidden effects.

Synthetic folders (benchmarks/loop_synthetic.py, functional forms other than the library's) are
written in the exchange format into tmp_path and read back with load_measured; the loop is never
told which effect the generator put in. The default run takes one seed per case class; the
ten-seed statistics are the slow test and benchmarks/bench_loop.py.
"""

from __future__ import annotations

import csv
import json
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from bench_loop import ACCEPTED, NOT_PHYSICAL, classify
from click.testing import CliRunner
from loop_synthetic import (
    kinematic_fd,
    write_discharge_folder,
    write_pressure_drop_folder,
    write_profile_folder,
)

from rom.cli.loop import loop
from rom.loop import CATEGORIES, NON_PHYSICAL, LoopError, LoopSettings, library, run_measured
from rom.loop.base import Observations, ProfileTerms
from rom.loop.effects import effects_for
from rom.loop.engine import Fit, aicc, cross_validate, fit, make_folds, predict
from rom.loop.models import (
    PressureDropModel,
    baseline_model,
    observations,
    wall_layer_pressure_gradient,
)
from rom.loop.profiles import _mean_retardation
from rom.loop.select import _form_check, make_outer_folds, run_loop
from rom.loop.verdict import discrepancy_check, unexplained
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
        "calibration",
        "non_bed_loss",
    }
    assert set(NON_PHYSICAL) == {"calibration", "non_bed_loss"}
    # the pressure drop has wall corrections of three literature forms
    walls = [
        e
        for e in effects
        if e.quantity == "pressure_drop" and e.category in ("wall_channelling", "wall_friction")
    ]
    assert len({e.apply for e in walls}) >= 3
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


def test_only_unmeasured_porosity_and_shared_calibration_terms_are_free(pd_control):
    obs = observations(pd_control, "pressure_drop")
    unmeasured = {m for m, mat in pd_control.materials.items() if mat.bulk_porosity is None}
    for level, cal in (
        ("none", []),
        ("scale", ["scale"]),
        ("constants", ["ergun_viscous", "ergun_inertial"]),
    ):
        names = [p.name for p in PressureDropModel(calibration_level=level).parameters(obs)]
        assert unmeasured and names == cal + [f"porosity[{m}]" for m in unmeasured]
    # never a scale per material: the terms do not depend on which points are given
    sub = obs.subset(np.arange(5))
    model = PressureDropModel(calibration_level="constants")
    assert [p.name for p in model.calibration(sub)] == [p.name for p in model.calibration(obs)]
    with pytest.raises(LoopError, match="allowed"):
        PressureDropModel(calibration_level="per_material")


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


def test_outer_folds_never_see_the_selection(tmp_path):
    """The outer prediction of a held-out material does not change when its values do, even
    though the selection (and so the model) on all points may."""
    write_pressure_drop_folder(
        tmp_path, ("particle_shape",), seed=3, n_materials=4, tubes_m=(0.15, 0.3)
    )
    data = load_measured(tmp_path)
    obs = observations(data, "pressure_drop")
    model, effects = baseline_model("pressure_drop"), effects_for("pressure_drop")
    settings = LoopSettings(max_loo=10, n_folds=4, n_permutations=20)
    folds, scheme = make_outer_folds(obs, settings)
    assert "whole materials" in scheme
    test = folds[0]
    assert len({obs.materials[i] for i in test}) >= 1
    assert not {obs.materials[i] for i in test} & {
        obs.materials[i] for i in np.setdiff1d(np.arange(obs.n), test)
    }
    a = run_loop(obs, model, effects, settings)
    changed = observations(data, "pressure_drop")
    changed.measured[test] *= np.exp(np.linspace(-0.5, 0.5, test.size))
    b = run_loop(changed, model, effects, settings)
    np.testing.assert_allclose(b.final_cv[test], a.final_cv[test], rtol=1e-9, equal_nan=True)
    np.testing.assert_allclose(b.baseline_cv[test], a.baseline_cv[test], rtol=1e-9, equal_nan=True)
    # the in-sample fit on all points sees the change
    assert not np.allclose(b.final_fit.predicted[test], a.final_fit.predicted[test], rtol=1e-6)


def test_aicc_refuses_more_parameters_than_the_points_support():
    assert math.isinf(aicc(1.0, n=4, k=2))
    assert aicc(1.0, n=6, k=1) < aicc(1.0, n=6, k=2)


def test_wear_that_shrinks_the_pellets_by_a_third_is_implausible(pd_control):
    obs = observations(pd_control, "pressure_drop")
    wear = next(e for e in effects_for("pressure_drop") if e.category == "particle_wear")
    t_max = float(np.nanmax(obs.inputs["trial_index"]))
    third = -math.log(2.0 / 3.0) / t_max
    assert "shrink the particles by 33 %" in wear.implausible(obs, np.array([third]))
    assert wear.implausible(obs, np.array([0.2 * third])) is None
    # every effect has a plausible range or an effect-level check, except where its fit
    # bounds are the physical limits (a no-slip wall stops the particles at the wall)
    for e in library():
        assert (
            e.plausibility is not None
            or any(p.plausible for p in e.parameters)
            or e.name in ("distributor_loss", "rough_wall_retardation")
        ), e.name


def test_verdict_names_structure_beyond_the_noise_and_stays_silent_on_noise():
    """A residual made by a step in one descriptor (not the linear-quadratic form the generic
    check fits) is named; pure noise at the stated level is not, and the generic check's
    false-positive rate over 20 noise seeds stays near its level."""
    n = 40
    settings = LoopSettings(n_permutations=60)
    false = 0
    for seed in range(20):
        rng = np.random.default_rng(seed)
        desc = {k: rng.uniform(0.0, 1.0, n) for k in ("d_over_D", "sphericity", "reynolds")}
        noise = np.full(n, 0.03)
        meas = np.exp(0.03 * rng.standard_normal(n))
        obs = Observations(
            "pressure_drop",
            tuple(f"c{i}" for i in range(n)),
            tuple(f"m{i % 6}" for i in range(n)),
            tuple(f"g{i}" for i in range(n)),
            meas,
            "Pa/m",
            noise,
            {},
            desc,
        )
        pred = np.ones(n)
        disc = discrepancy_check(obs, pred, settings)
        found, why = unexplained(obs, pred, settings, disc)
        assert found == () and "within the noise" in why
        false += disc.verdict == "missing term"
        if seed < 3:
            step = np.where(desc["d_over_D"] > 0.5, 0.12, 0.0)
            obs2 = replace(obs, measured=meas * np.exp(step))
            disc = discrepancy_check(obs2, pred, settings)
            found, why = unexplained(obs2, pred, settings, disc)
            assert disc.verdict == "missing term"
            assert found[0].descriptor == "d_over_D" and found[0].significant, why
            assert found[0].partial_r > 0.5 and found[0].p_value < 1e-6
    assert false <= 4  # expected 1 at the 5 % level


def test_form_check_says_when_the_residual_still_follows_the_descriptor():
    n = 30
    x = np.linspace(0.0, 1.0, n)
    obs = Observations(
        "pressure_drop",
        tuple(f"c{i}" for i in range(n)),
        ("m",) * n,
        tuple(f"g{i}" for i in range(n)),
        np.ones(n),
        "Pa/m",
        None,
        {},
        {"trial_index": x},
    )
    wear = next(e for e in effects_for("pressure_drop") if e.category == "particle_wear")
    rng = np.random.default_rng(0)
    noise_only = 0.01 * rng.standard_normal(n)
    still_linear = 0.05 * x + 0.001 * rng.standard_normal(n)
    for z, fits in ((noise_only, True), (still_linear, False)):
        f = Fit((), np.zeros(0), np.zeros(0), np.ones(n), z, 0.0, True)
        check = _form_check(obs, f, wear, LoopSettings())
        assert check.fits is fits and check.descriptor == "trial_index"


# ---------------------------------------------------------------------------------------------
# Detection of hidden effects: one seed per class here, ten in the slow test and the benchmark
# ---------------------------------------------------------------------------------------------

PRESSURE_CASES = [
    (),
    ("offset",),
    ("drift",),
    ("non_bed_loss",),
    ("ergun_form",),
    ("wall_correction",),
    ("wall_correction", "particle_shape"),
]
PROFILE_CASES = [(), ("wall_friction",)]
DISCHARGE_CASES = [(), ("gas_counterflow",)]
#: Materials of the pressure-drop cases (54 points; the benchmark uses the same).
N_MATERIALS = 6


def _check_detection(result, hidden, noise=None):
    added = [(e.name, e.category) for e in result.added]
    outcome = classify(hidden, added)
    trials = [(t.round, t.name, t.cv_error, t.reason) for t in result.trials]
    assert not outcome["false_attribution"], (added, trials)
    assert outcome["detected"], (added, trials)
    physical = [h for h in hidden if h not in NOT_PHYSICAL]
    if physical:
        assert result.cv_error_after <= 0.5 * result.cv_error_before
        if noise is not None:
            assert result.cv_error_after <= 1.5 * noise, result.cv_error_after
    elif not hidden:
        assert result.cv_error_after <= 1.05 * result.cv_error_before


@pytest.mark.parametrize("hidden", PRESSURE_CASES, ids=lambda h: "+".join(h) or "control")
def test_pressure_drop_loop_finds_the_hidden_effect(hidden, tmp_path):
    seed = 20 + PRESSURE_CASES.index(hidden)
    truth = write_pressure_drop_folder(tmp_path, hidden, seed=seed, n_materials=N_MATERIALS)
    data = load_measured(tmp_path)
    assert not data.warnings()
    result = run_measured(data, ["pressure_drop"])["pressure_drop"]
    assert result.obs.n == truth.n_points
    assert result.selection.calibration_level == "constants"
    _check_detection(result, hidden, truth.noise)
    if hidden in (("offset",), ("ergun_form",)):
        # the calibrated constants carry the offset and the model form
        assert result.added == ()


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


SLOW_CASES = PRESSURE_CASES + [("size_distribution",), ("particle_shape",)]
#: Classes whose outer held-out error must come within 1.25x the noise, and their size: with
#: whole materials held out, two effects need ten materials for the second one to transfer.
NOISE_CASES = {("wall_correction",): N_MATERIALS, ("wall_correction", "particle_shape"): 10}


@pytest.mark.slow
@pytest.mark.parametrize("hidden", SLOW_CASES, ids=lambda h: "+".join(h) or "control")
def test_pressure_drop_detection_over_ten_seeds(hidden, tmp_path):
    """Ten seeds per class: no physical effect on controls, offsets, drifts, non-bed loss and
    model-form error (0 of 10); hidden physical effects found in at least 8 of 10 with no false
    attribution beside them; for the wall correction and the two effects the median outer
    held-out error within 1.25x the noise and none beyond 1.5x (benchmarks/bench_loop.py gives
    the same statistics per class)."""
    false = found = 0
    ratio = []
    n_mat = NOISE_CASES.get(hidden, N_MATERIALS)
    for seed in range(10):
        folder = tmp_path / str(seed)
        truth = write_pressure_drop_folder(folder, hidden, seed=seed, n_materials=n_mat)
        res = run_measured(load_measured(folder), ["pressure_drop"])["pressure_drop"]
        outcome = classify(hidden, [(e.name, e.category) for e in res.added])
        false += outcome["false_attribution"]
        found += outcome["detected"]
        ratio.append(res.cv_error_after / truth.noise)
    assert false == 0
    if any(h not in NOT_PHYSICAL for h in hidden):
        assert found >= 8, found
    if hidden in NOISE_CASES:
        assert np.median(ratio) <= 1.25 and max(ratio) <= 1.5, ratio


def test_every_generator_effect_has_accepted_categories():
    from loop_synthetic import PRESSURE_DROP_EFFECTS

    for h in PRESSURE_DROP_EFFECTS:
        assert h in ACCEPTED or h in NOT_PHYSICAL
        for c in ACCEPTED.get(h, ()):
            assert c in CATEGORIES


# ---------------------------------------------------------------------------------------------
# Shared tables, bad rows and command line
# ---------------------------------------------------------------------------------------------


def test_loop_on_the_shared_tables(measured_dir):
    data = load_measured(measured_dir)
    res = run_measured(data)
    pd_ = res["pressure_drop"]
    assert pd_.cv_scheme == "leave-one-out"
    assert "porosity[wood_15]" in pd_.baseline_fit.names
    assert {t.name for t in pd_.trials} | {n for n, _, _ in pd_.not_applicable} == {
        e.name for e in library() if e.quantity == "pressure_drop"
    }
    dis = res["discharge"]
    assert dis.baseline_fit.names == ("beverloo_c", "beverloo_k")
    for q, r in res.items():
        assert math.isfinite(r.cv_error_before) and math.isfinite(r.cv_error_after)
        assert r.cv_error_after <= r.cv_error_before
        # where the error stays high, the verdict names the structure that remains
        if r.cv_error_after > {"pressure_drop": 0.05, "discharge": 0.10}[q]:
            assert r.unexplained and r.unexplained[0].descriptor in r.obs.descriptors
            assert r.unexplained_reason
    assert dis.unexplained[0].descriptor == "d_over_D"


def _edit_csv(path, case_id, column, value):
    rows = list(csv.reader(path.open()))
    j = rows[0].index(column)
    for r in rows[1:]:
        if r[0] == case_id:
            r[j] = value
    with path.open("w", newline="") as fh:
        csv.writer(fh).writerows(rows)


def test_zero_and_astronomical_rows_are_excluded_not_a_traceback(measured_copy):
    pd_csv = measured_copy / "tube_pressure_drop.csv"
    _edit_csv(pd_csv, "T12.1", "dp_per_m_Pa_m", "0")
    _edit_csv(pd_csv, "T15.1", "dp_per_m_Pa_m", "1e300")
    _edit_csv(measured_copy / "tube_discharge.csv", "D12.1", "orifice_diameter_m", "0.5")
    data = load_measured(measured_copy)
    res = run_measured(data)
    for q, case in (("pressure_drop", "T12.1"), ("pressure_drop", "T15.1"), ("discharge", "D12.1")):
        assert case not in res[q].obs.case_ids
        assert case in {c for c, _ in res[q].obs.skipped} or case not in {
            p.case_id for p in getattr(data, q if q == "discharge" else "pressure_drop")
        }
        assert math.isfinite(res[q].cv_error_after)


def test_a_table_without_usable_rows_is_a_typed_error(measured_copy):
    pd_csv = measured_copy / "tube_pressure_drop.csv"
    for case in ("T12.1", "T12.2", "T15.1", "T15.2", "TDR.1", "TDR.2"):
        _edit_csv(pd_csv, case, "dp_per_m_Pa_m", "0")
    data = load_measured(measured_copy)
    with pytest.raises(LoopError, match="no usable rows in tube_pressure_drop.csv"):
        run_measured(data, ["pressure_drop"])


def test_cli_writes_report_and_json(tmp_path):
    folder = tmp_path / "data"
    write_discharge_folder(folder, ("gas_counterflow",), seed=2, n_materials=6)
    out = tmp_path / "out"
    js = tmp_path / "loop.json"
    r = CliRunner().invoke(loop, [str(folder), "--out", str(out), "--json", str(js)])
    assert r.exit_code == 0, r.output

    def no_nan(x):
        raise AssertionError(f"non-finite JSON number {x}")

    payload = json.loads(js.read_text(), parse_constant=no_nan)
    q = payload["quantities"]["discharge"]
    for key in (
        "error_metric",
        "error_before",
        "error_after",
        "cv_error_before",
        "cv_error_after",
        "inner_cv_error_before",
        "inner_cv_error_after",
        "effects_added",
        "effects_tried",
        "unexplained",
        "calibration",
    ):
        assert key in q
    assert q["effects_added"][0]["category"] == "gas_counterflow"
    assert set(q["effects_added"][0]["parameters"]) == {"orifice_gradient_ratio"}
    assert {"name", "category", "parameters"} <= set(q["effects_added"][0])
    for u in q["unexplained"]:
        assert {"descriptor", "partial_r", "p_value"} <= set(u)
    assert (out / "loop.md").read_text().count("gas_counterflow") >= 1
    assert (out / "discharge_residuals.png").stat().st_size > 1000


def test_cli_quantity_without_rows_is_a_usage_error(tmp_path):
    write_discharge_folder(tmp_path, (), seed=1, n_materials=4)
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
    # the FEM's near-stagnant corners give velocities a hair below zero, which the reader flags
    assert all("upward descent velocity" in f.message for f in data.warnings())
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

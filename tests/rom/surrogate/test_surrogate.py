"""Surrogates: a tiny model trained end to end in seconds; persistence, purity, domain guard."""

from __future__ import annotations

import json
import warnings
from dataclasses import replace

import numpy as np
import pytest

from rom.surrogate import (
    OutOfDomainWarning,
    Surrogate,
    SurrogateError,
    TrainConfig,
    dataset_inputs,
    rel_l2,
    train,
)
from rom.sweeps.spec import parse_spec
from rom.sweeps.store import OK

FAST = TrainConfig(
    members=5,
    width=32,
    depth=2,
    max_epochs=200,
    lbfgs_steps=30,
    patience=5,
    lr=1e-2,
    cv_folds=2,
    seed=1,
)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, tiny_spec, generate_quietly):
    path = tmp_path_factory.mktemp("ds") / "tiny.h5"
    ds = generate_quietly(parse_spec(tiny_spec("kinematic")), path)
    assert (ds.status == OK).all()
    model = train(ds, config=FAST, design="auto", dataset_hash="test")
    return ds, model


def test_trains_and_predicts_held_out_points(tiny):
    ds, model = tiny
    fit = set(model.meta["training"]["fit_rows"])
    held = np.array([i for i in range(ds.n_samples) if i not in fit])
    p = model.predict(dataset_inputs(ds, held), warn=False)
    err = rel_l2(p.mean["profiles_m_s"], ds.outputs["profiles_m_s"][held])
    # a 2-parameter family of smooth profiles: a tiny ensemble gets within a few per cent
    assert np.median(err) < 0.05
    assert np.median(rel_l2(p.mean["discharge_m3_s"], ds.outputs["discharge_m3_s"][held])) < 0.05
    # both profile designs were compared by cross-validation and the better one kept
    sc = model.meta["scores"]["profiles_m_s"]
    assert set(sc["cv_median_rel_l2"]) == {"pod", "direct"}
    assert sc["design"] == min(sc["cv_median_rel_l2"], key=sc["cv_median_rel_l2"].get)
    # NaN where the level lies outside the hopper wall, in the data and the prediction alike
    assert np.array_equal(
        np.isnan(p.mean["profiles_m_s"][0]), np.isnan(ds.outputs["profiles_m_s"][held[0]])
    )
    assert np.all(p.lower["discharge_m3_s"] <= p.mean["discharge_m3_s"])
    assert np.all(p.mean["discharge_m3_s"] <= p.upper["discharge_m3_s"])


def test_save_load_round_trip_and_purity(tiny, tmp_path):
    ds, model = tiny
    rows = np.arange(10)
    x = dataset_inputs(ds, rows)
    a = model.predict(x, warn=False)
    b = model.predict(x, warn=False)  # pure: same answer, model unchanged
    for k in a.mean:
        np.testing.assert_array_equal(a.mean[k], b.mean[k])
    folder = model.save(tmp_path / "m")
    meta = json.loads((folder / "model.json").read_text())
    assert meta["training"]["dataset_hash"] == "test"
    assert set(meta["inputs"]["numeric"]) == {"slide_opening_m", "discharge_rate_m3_s"}
    assert meta["outputs"]["profiles_m_s"]["unit"] == "m/s"
    back = Surrogate.load(folder)
    c = back.predict(x, warn=False)
    for k in a.mean:
        np.testing.assert_allclose(c.mean[k], a.mean[k], rtol=1e-12, equal_nan=True)
        np.testing.assert_allclose(c.upper[k], a.upper[k], rtol=1e-12, equal_nan=True)
    with pytest.raises(SurrogateError, match="not a saved surrogate"):
        Surrogate.load(tmp_path / "nothing")


def test_out_of_domain_is_flagged_and_warned(tiny):
    _, model = tiny
    x = {"slide_opening_m": np.array([0.10, 0.30]), "discharge_rate_m3_s": np.array([0.003, 0.003])}
    with pytest.warns(OutOfDomainWarning, match="1 of 2 inputs lie outside the training domain"):
        p = model.predict(x)
    assert p.in_domain.tolist() == [True, False]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model.predict({k: v[:1] for k, v in x.items()})  # inside: no warning
    with pytest.raises(SurrogateError, match="inputs missing: discharge_rate_m3_s"):
        model.predict({"slide_opening_m": np.array([0.1])})


def test_reproducible_training(tiny):
    ds, model = tiny
    again = train(ds, outputs=("discharge_m3_s",), config=FAST, dataset_hash="test")
    x = dataset_inputs(ds, np.arange(5))
    np.testing.assert_array_equal(
        again.predict(x, warn=False).mean["discharge_m3_s"],
        model.predict(x, warn=False).mean["discharge_m3_s"],
    )


def test_bad_requests(tiny):
    ds, _ = tiny
    with pytest.raises(SurrogateError, match="not in the dataset"):
        train(ds, outputs=("temperature",), config=FAST)
    with pytest.raises(SurrogateError, match="at least 10"):
        train(ds, rows=np.arange(5), config=FAST)
    with pytest.raises(SurrogateError, match="at least 2"):
        TrainConfig(members=1)


def test_check_against_the_full_solver(tiny, tmp_path):
    from rom.surrogate.check import run_check

    _, model = tiny
    folder = model.save(tmp_path / "m")
    rep = run_check(folder, 8, tmp_path / "chk", workers=0, log=lambda m: None)
    out = json.loads((tmp_path / "chk" / "check.json").read_text())
    assert {"median_rel_l2", "p95_rel_l2", "coverage_90", "speedup"} <= set(out)
    assert out["primary_output"] == "profiles_m_s" and rep.n_ok == 8
    assert 0.0 <= out["coverage_90"] <= 1.0 and out["median_rel_l2"] < 0.05
    assert (tmp_path / "chk" / "parity.png").stat().st_size > 5000
    # the check points are fresh (new seed) and inside the training box
    from rom.sweeps.store import load_dataset

    chk = load_dataset(tmp_path / "chk" / "check.h5")
    lo, hi = (
        dict(zip(model.space.numeric, model.space.low, strict=False)),
        dict(zip(model.space.numeric, model.space.high, strict=False)),
    )
    for name in model.space.numeric:
        assert np.all(chk.inputs[name] >= lo[name]) and np.all(chk.inputs[name] <= hi[name])


def test_optimise_verifies_the_optimum(tiny, tmp_path):
    from rom.errors import OptimiseError
    from rom.optimise import Goal, optimise

    _, model = tiny
    folder = model.save(tmp_path / "m")
    res = optimise(
        folder,
        Goal(objectives=("uniformity",), level="level_2"),
        tmp_path / "opt",
        trials=12,
        rounds=1,
        log=lambda m: None,
    )
    (best,) = res.optima
    assert best.solver is not None and best.agrees is not None
    # the solver's own uniformity at the optimum is close to the surrogate's
    assert abs(best.solver[0] - best.surrogate[0]) < 0.05 * best.solver[0]
    lo, hi = model.space.low, model.space.high
    for k, name in enumerate(model.space.numeric):
        assert lo[k] <= best.params[name] <= hi[k]
    saved = json.loads((tmp_path / "opt" / "optimise.json").read_text())
    assert saved["objectives"] == ["uniformity"] and saved["rounds"][0]["trials"] == 12
    assert (tmp_path / "opt" / "optimisation_round1.png").exists()
    assert (tmp_path / "opt" / "study.db").exists()  # optuna RDB storage (SQLite)
    with pytest.raises(OptimiseError, match="objective 'pressure_drop' needs one of the outputs"):
        optimise(
            folder,
            Goal(objectives=("pressure_drop",)),
            tmp_path / "o2",
            trials=2,
            log=lambda m: None,
        )
    with pytest.raises(OptimiseError, match="level 'level_9' is not one of"):
        optimise(folder, Goal(level="level_9"), tmp_path / "o3", trials=2, log=lambda m: None)


def test_rerun_resumes_the_same_study_and_says_so(tiny, tmp_path):
    """The same request into the same --out resumes its study (said in the log) without adding
    trials, so the optimum is the same; another goal or another model opens a study of its own."""
    from rom.optimise import Goal, optimise

    ds, model = tiny
    folder = model.save(tmp_path / "m")
    goal = Goal(objectives=("uniformity",), level="level_2")
    first_log: list[str] = []
    first = optimise(folder, goal, tmp_path / "opt", trials=4, rounds=1, log=first_log.append)
    second_log: list[str] = []
    second = optimise(folder, goal, tmp_path / "opt", trials=4, rounds=1, log=second_log.append)
    assert not any("resuming" in m for m in first_log)
    assert any("resuming the existing study" in m and "4 of 4" in m for m in second_log)
    assert second.rounds[0]["trials"] == 4
    assert second.optima[0].params == first.optima[0].params
    assert second.rounds[0]["study"] == first.rounds[0]["study"]
    # a wider goal (another level) and a second model trained on the same data: new studies
    other_goal = optimise(
        folder, Goal(level="level_1"), tmp_path / "opt", trials=2, rounds=1, log=lambda m: None
    )
    assert other_goal.rounds[0]["study"] != first.rounds[0]["study"]
    quick = replace(FAST, seed=2, members=2, max_epochs=10, lbfgs_steps=1, patience=1)
    model2 = train(ds, config=quick, design="direct", dataset_hash="test")
    folder2 = model2.save(tmp_path / "m2")
    log2: list[str] = []
    res2 = optimise(folder2, goal, tmp_path / "opt", trials=2, rounds=1, log=log2.append)
    assert res2.rounds[0]["study"] != first.rounds[0]["study"]
    assert not any("resuming" in m for m in log2)


def test_optimiser_refuses_requests_outside_the_model(tiny, tmp_path):
    """Fixed values outside the training box and non-positive targets are refused up front;
    every trial the study ran lies in the domain the model was trained on."""
    from rom.errors import OptimiseError
    from rom.optimise import Goal, optimise

    _, model = tiny
    folder = model.save(tmp_path / "m")
    hi = dict(zip(model.space.numeric, model.space.high, strict=True))
    name = model.space.numeric[0]
    with pytest.raises(OptimiseError, match="outside the surrogate's training box"):
        optimise(
            folder,
            Goal(fixed=((name, 2.0 * hi[name]),)),
            tmp_path / "o",
            trials=2,
            log=lambda m: None,
        )
    for bad in (-3e-3, 0.0, float("nan")):
        with pytest.raises(OptimiseError, match="target throughput"):
            Goal(objectives=("throughput",), target_throughput_m3_s=bad)
    res = optimise(folder, Goal(level="level_2"), tmp_path / "o2", trials=4, rounds=1, log=print)
    import optuna

    study = optuna.load_study(
        study_name=res.rounds[0]["study"], storage=f"sqlite:///{tmp_path / 'o2' / 'study.db'}"
    )
    assert all(t.user_attrs["eval"]["in_domain"] for t in study.trials)

"""Multi-fidelity correction: pays on a smooth bias, not on unrelated data; persistence; errors.

Synthetic in-memory data (rom.sweeps.store): a low-fidelity family of profiles with structure a
quadratic in the inputs cannot follow, and high-fidelity samples made from it.
"""

from __future__ import annotations

import json
import shutil
import warnings

import numpy as np
import pytest

from rom.surrogate import (
    FunctionLow,
    InputLink,
    MFConfig,
    MultiFidelityError,
    MultiFidelityModel,
    OutOfDomainWarning,
    SurrogateLow,
    TrainConfig,
    fit_multifidelity,
    link_inputs,
    rel_l2,
    score_table,
    train,
)
from rom.sweeps.store import OK, Dataset, new_dataset, record

X = np.linspace(0.0, 1.0, 20)
LEVELS = np.array([0.5, 1.0, 1.5])
GRIDS = {"x_m": X, "level_z_m": LEVELS}
RIDGE = MFConfig(network=None, routes=("ridge",))
TINY_NET = TrainConfig(
    members=2, width=8, depth=1, max_epochs=30, lbfgs_steps=2, patience=1, lr=1e-2, seed=3
)


def lo_fn(inp: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    a = np.asarray(inp["a"], dtype=float)
    b = np.asarray(inp["b"], dtype=float)
    amp = 1.0 + 0.5 * np.sin(4.0 * a + 3.0 * b)
    width = 0.05 + 0.2 * LEVELS[None, :, None] * (0.5 + b[:, None, None])
    prof = amp[:, None, None] * np.exp(-(X[None, None, :] ** 2) / width)
    return {"profile": prof, "q": amp}


def make_low(grids: dict[str, np.ndarray] | None = None) -> FunctionLow:
    return FunctionLow(
        "synthetic",
        lo_fn,
        ("a", "b"),
        {"profile": (3, 20), "q": ()},
        GRIDS if grids is None else grids,
    )


def truth(kind: str, a: np.ndarray, b: np.ndarray) -> dict[str, np.ndarray]:
    """High-fidelity outputs: low fidelity plus a smooth bias, or something unrelated."""
    lo = lo_fn({"a": a, "b": b})
    x, z = X[None, None, :], LEVELS[None, :, None]
    a3, b3 = a[:, None, None], b[:, None, None]
    if kind == "bias":
        prof = lo["profile"] + 0.15 * (a3 - 0.3) * np.cos(np.pi * x) + 0.1 * b3 * z * x
        return {"profile": prof, "q": 1.1 * lo["q"] + 0.05 * a}
    prof = (0.8 + 0.3 * np.cos(2.0 * a3) * b3) * (1.0 - 0.5 * x * z)
    return {"profile": prof, "q": 0.7 + 0.2 * np.cos(2.0 * a) * b}


def hi_dataset(
    kind: str,
    n: int,
    seed: int = 0,
    noise: float = 0.0,
    grids: dict[str, np.ndarray] | None = None,
) -> Dataset:
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0.0, 1.0, (n, 2))
    pts[:4] = [(0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0)]  # the domain is the unit square
    ds = new_dataset(
        attrs={"spec_name": "synthetic_hi", "solver": "synthetic"},
        design=[{"a": float(p[0]), "b": float(p[1])} for p in pts],
        input_order=["a", "b"],
        output_specs=[("profile", (3, 20), "m/s", "profile"), ("q", (), "m3/s", "discharge")],
        grids=GRIDS if grids is None else grids,
        seeds=np.arange(n),
    )
    t = truth(kind, pts[:, 0], pts[:, 1])
    for i in range(n):
        vals = {k: v[i] * (1.0 + noise * rng.standard_normal(v[i].shape)) for k, v in t.items()}
        record(
            ds,
            i,
            status=OK,
            values=vals,
            error="",
            wall_s=0.0,
            host="",
            case_hash="",
            provenance={},
        )
    return ds


def fresh(n: int = 64, seed: int = 99) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {"a": rng.uniform(0.05, 0.95, n), "b": rng.uniform(0.05, 0.95, n)}


def test_correction_pays_on_a_smooth_bias():
    ds = hi_dataset("bias", 14)
    model = fit_multifidelity(make_low(), ds, config=RIDGE)
    for name in ("profile", "q"):
        sc = model.meta["scores"][name]
        med = sc["cv_median_rel_l2"]
        assert sc["pays"] and sc["chosen"] == "correction"
        assert med["correction"] < 0.5 * min(med["lo_only"], med["hi_only"])
    # the discharge is exactly 1.1 f_L + 0.05 a: rho is the slope
    assert model.meta["scores"]["q"]["rho"] == pytest.approx(1.1, abs=0.02)
    # on fresh points the correction beats the low fidelity by far, and its intervals cover
    inp = fresh()
    p = model.predict(inp)
    t = truth("bias", inp["a"], inp["b"])
    err = rel_l2(p.mean["profile"], t["profile"])
    err_lo = rel_l2(lo_fn(inp)["profile"], t["profile"])
    assert np.median(err) < 0.01 < np.median(err_lo)
    inside = (t["profile"] >= p.lower["profile"]) & (t["profile"] <= p.upper["profile"])
    assert inside.mean() >= 0.85
    assert p.candidate == {"profile": "correction (ridge)", "q": "correction (ridge)"}
    # every candidate is kept, fitted on all samples: the fidelities compared on new points
    p_lo = model.predict(inp, candidate="lo_only")
    np.testing.assert_allclose(p_lo.mean["profile"], lo_fn(inp)["profile"], rtol=1e-12)
    err_hi = rel_l2(model.predict(inp, candidate="hi_only").mean["profile"], t["profile"])
    assert np.median(err) < 0.2 * np.median(err_hi)
    with pytest.raises(MultiFidelityError, match="candidate"):
        model.predict(inp, candidate="both")
    assert "correction" in score_table(model)


def test_unrelated_high_fidelity_does_not_pay():
    ds = hi_dataset("unrelated", 14, noise=0.01)
    model = fit_multifidelity(make_low(), ds, config=RIDGE)
    for name in ("profile", "q"):
        sc = model.meta["scores"][name]
        assert not sc["pays"]
        assert sc["chosen"] == "hi_only"
        assert "does not pay" in sc["note"]
        med = sc["cv_median_rel_l2"]
        assert med["hi_only"] < med["lo_only"]
    # the low fidelity is not even evaluated for a hi_only model
    p = model.predict(fresh(8))
    assert all(c.startswith("hi_only") for c in p.candidate.values())


def test_output_fed_input_is_predicted_hi_only_and_chained():
    """A low-fidelity input taken from a high-fidelity output (the DEM discharge case)."""

    def lo_q(inp: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        out = lo_fn({"a": inp["a"], "b": inp["q"] - 1.0})
        return {"profile": out["profile"]}

    low = FunctionLow("needs_q", lo_q, ("a", "q"), {"profile": (3, 20)}, GRIDS)
    ds = hi_dataset("bias", 12)
    ds.outputs["q"] = 1.0 + ds.inputs["b"] + 0.01 * ds.inputs["a"]  # b = q - 1, nearly
    links = link_inputs(low, ds)
    assert links == (InputLink("a", "input", "a"), InputLink("q", "output", "q"))
    model = fit_multifidelity(low, ds, config=RIDGE)
    assert model.meta["scores"]["q"]["chosen"] == "hi_only"
    assert "feeds" in model.meta["scores"]["q"]["note"]
    inp = fresh(16)
    p = model.predict(inp)  # no q among the inputs: it is predicted first
    assert np.median(rel_l2(p.mean["q"], 1.0 + inp["b"] + 0.01 * inp["a"])) < 1e-3
    assert model.meta["scores"]["profile"]["pays"]
    # under another name (the FEM input discharge_rate_m3_s from the DEM output discharge_m3_s)
    renamed = FunctionLow(
        "rate",
        lambda inp: lo_q({"a": inp["a"], "q": inp["rate"]}),
        ("a", "rate"),
        {"profile": (3, 20)},
        GRIDS,
    )
    links = link_inputs(renamed, ds, from_outputs={"rate": "q"})
    assert links[1] == InputLink("rate", "output", "q")
    with pytest.raises(MultiFidelityError, match="from_outputs"):
        link_inputs(renamed, ds)
    with pytest.raises(MultiFidelityError, match="not a scalar high-fidelity output"):
        link_inputs(renamed, ds, from_outputs={"rate": "profile"})


@pytest.fixture(scope="module")
def lo_folder(tmp_path_factory):
    """A real saved surrogate of the low-fidelity discharge, on a smaller box than [0, 1]^2."""
    rng = np.random.default_rng(4)
    pts = rng.uniform(0.0, 1.0, (24, 2))
    lo_ds = new_dataset(
        attrs={"spec_name": "synthetic_lo"},
        design=[{"a": p[0], "b": p[1]} for p in pts],
        input_order=["a", "b"],
        output_specs=[("q", (), "m3/s", "discharge")],
        grids={},
        seeds=np.arange(24),
    )
    for i, v in enumerate(lo_fn({"a": pts[:, 0], "b": pts[:, 1]})["q"]):
        record(
            lo_ds,
            i,
            status=OK,
            values={"q": v},
            error="",
            wall_s=0.0,
            host="",
            case_hash="",
            provenance={},
        )
    folder = tmp_path_factory.mktemp("lo") / "lo"
    train(lo_ds, config=TINY_NET).save(folder)
    return folder


def test_save_load_round_trip(tmp_path, lo_folder):
    # a real saved surrogate as the low fidelity, the network route forced for hi_only
    shutil.copytree(lo_folder, tmp_path / "lo")
    low = SurrogateLow.from_folder(tmp_path / "lo")
    ds = hi_dataset("unrelated", 12)
    cfg = MFConfig(network=TINY_NET, routes=("net",), loo_max=4, folds=3, cv_members=1)
    # the low-fidelity surrogate was trained on a smaller box than the high-fidelity samples
    with pytest.warns(OutOfDomainWarning, match="outside the low-fidelity model's domain"):
        model = fit_multifidelity(low, ds, outputs=("q",), config=cfg)
    assert model.meta["training"]["low_out_of_domain"] > 0
    assert model.meta["scores"]["q"]["route"] == {"hi_only": "net", "correction": "net"}
    assert model.hi_net is not None and model.meta["training"]["folds"] == 3
    model.save(tmp_path / "mf")
    back = MultiFidelityModel.load(tmp_path / "mf")
    inp = fresh(32)
    p1, p2 = model.predict(inp, warn=False), back.predict(inp, warn=False)
    for k in ("q",):
        np.testing.assert_allclose(p2.mean[k], p1.mean[k], rtol=1e-6)
        np.testing.assert_allclose(p2.upper[k], p1.upper[k], rtol=1e-6)
    assert back.meta["scores"] == model.meta["scores"]
    # a changed low-fidelity model is refused
    doc = json.loads((tmp_path / "lo" / "model.json").read_text())
    (tmp_path / "lo" / "model.json").write_text(json.dumps(doc, indent=4))
    with pytest.raises(MultiFidelityError, match="does not match"):
        MultiFidelityModel.load(tmp_path / "mf")
    # a function low fidelity must be passed back, and be the same one
    ridge_model = fit_multifidelity(make_low(), hi_dataset("bias", 8), config=RIDGE)
    ridge_model.save(tmp_path / "mf2")
    with pytest.raises(MultiFidelityError, match="pass it as low="):
        MultiFidelityModel.load(tmp_path / "mf2")
    again = MultiFidelityModel.load(tmp_path / "mf2", low=make_low())
    p3 = again.predict(inp, warn=False)
    np.testing.assert_allclose(
        p3.mean["profile"], ridge_model.predict(inp).mean["profile"], rtol=1e-12
    )


def test_predict_is_pure_batched_and_guarded():
    model = fit_multifidelity(make_low(), hi_dataset("bias", 10), config=RIDGE)
    inp = fresh(20)
    p1 = model.predict(inp)
    one = model.predict({k: v[3:4] for k, v in inp.items()})
    np.testing.assert_allclose(one.mean["profile"][0], p1.mean["profile"][3], rtol=1e-12)
    np.testing.assert_array_equal(model.predict(inp).mean["q"], p1.mean["q"])
    with pytest.warns(OutOfDomainWarning):
        p = model.predict({"a": np.array([0.5, 3.0]), "b": np.array([0.5, 0.5])})
    assert p.in_domain.tolist() == [True, False]


def test_bad_inputs_are_refused():
    low = make_low()
    with pytest.raises(MultiFidelityError, match="at least 6"):
        fit_multifidelity(low, hi_dataset("bias", 5), config=RIDGE)
    shifted = {"x_m": X + 0.01, "level_z_m": LEVELS}
    with pytest.raises(MultiFidelityError, match="grid x_m differs"):
        fit_multifidelity(make_low(shifted), hi_dataset("bias", 8), config=RIDGE)
    # a coarser high-fidelity grid that is a subset is mapped; one that is not, is refused
    ds_sub = hi_dataset("bias", 8)
    ds_sub.outputs["profile"] = ds_sub.outputs["profile"][:, :, ::2]
    ds_sub.grids["x_m"] = X[::2]
    model = fit_multifidelity(low, ds_sub, config=RIDGE)
    assert model.heads["profile"].maps == [None, list(range(0, 20, 2))]
    ds_off = hi_dataset("bias", 8)
    ds_off.outputs["profile"] = ds_off.outputs["profile"][:, :, :10]
    ds_off.grids["x_m"] = X[:10] + 0.013
    with pytest.raises(MultiFidelityError, match="not a subset"):
        fit_multifidelity(low, ds_off, config=RIDGE)
    ds_nogrid = hi_dataset("bias", 8, grids={"level_z_m": LEVELS})
    ds_nogrid.outputs["profile"] = ds_nogrid.outputs["profile"][:, :, :10]
    with pytest.raises(MultiFidelityError, match="no grid of those lengths"):
        fit_multifidelity(low, ds_nogrid, config=RIDGE)
    needs_c = FunctionLow("c", lo_fn, ("a", "b", "c"), {"q": ()}, {})
    with pytest.raises(MultiFidelityError, match=r"fixed=\{'c'"):
        fit_multifidelity(needs_c, hi_dataset("bias", 8), config=RIDGE)
    with pytest.raises(MultiFidelityError, match="no low-fidelity counterpart"):
        fit_multifidelity(
            FunctionLow("q", lo_fn, ("a", "b"), {"q": ()}, {}),
            hi_dataset("bias", 8),
            outputs=("profile",),
            config=RIDGE,
        )
    with pytest.raises(MultiFidelityError, match="routes"):
        MFConfig(routes=("spline",))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        link_inputs(needs_c, hi_dataset("bias", 8), fixed={"c": 0.2})


@pytest.mark.filterwarnings("ignore::rom.surrogate.OutOfDomainWarning")
def test_cli_train_mf(tmp_path, lo_folder):
    from click.testing import CliRunner

    from rom.cli.mf import train_mf
    from rom.sweeps.store import commit

    commit(hi_dataset("bias", 10), tmp_path / "hi.h5")
    args = [
        "--low",
        str(lo_folder),
        "--high",
        str(tmp_path / "hi.h5"),
        "--out",
        str(tmp_path / "mf"),
        "--json",
        str(tmp_path / "mf.json"),
        "--no-network",
    ]
    res = CliRunner().invoke(train_mf, args)
    assert res.exit_code == 0, res.output
    assert "lo_only med/p95" in res.output and "pays" in res.output
    payload = json.loads((tmp_path / "mf.json").read_text())
    assert set(payload["scores"]) == {"q"}
    assert MultiFidelityModel.load(tmp_path / "mf").outputs == ("q",)
    res = CliRunner().invoke(train_mf, [*args, "--fixed", "bogus"])
    assert res.exit_code == 2 and "NAME=VALUE" in res.output
    res = CliRunner().invoke(train_mf, [*args, "--fixed", "c=1"])
    assert isinstance(res.exception, MultiFidelityError)


def test_ridge_route_recovers_a_linear_output_exactly():
    """An output linear in the inputs (the FEM discharge is imposed): no quadratic overfit."""
    ds = hi_dataset("bias", 12)
    ds.outputs["q"] = 2.0 * ds.inputs["a"] + 3.0 * ds.inputs["b"] + 1.0
    model = fit_multifidelity(make_low(), ds, outputs=("q",), config=RIDGE)
    sc = model.meta["scores"]["q"]
    assert sc["cv_p95_rel_l2"]["hi_only"] < 1e-8
    assert model.candidates["q"]["hi_only"].ridge.degree == [1]
    inp = fresh(16)
    p = model.predict(inp, candidate="hi_only")
    np.testing.assert_allclose(p.mean["q"], 2.0 * inp["a"] + 3.0 * inp["b"] + 1.0, rtol=1e-8)

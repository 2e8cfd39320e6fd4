"""Sweep specs, the HDF5 store and the dataset runner: validation, resume, SIGKILL safety."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

import rom.sweeps.runner as jobs
from rom.sweeps.solvers import get_solver
from rom.sweeps.spec import SpecError, parse_spec
from rom.sweeps.store import FAILED, MISSING, OK, load_dataset


@pytest.fixture
def spec(tiny_spec):
    """The tiny closed-form sweep with ``n`` samples, a sampler and extra TOML."""

    def make(n=16, sampler="sobol", extra=""):
        return parse_spec(tiny_spec("closed_form", samples=n, sampler=sampler) + extra)

    return make


@pytest.mark.parametrize(
    ("top", "edit", "message"),
    [
        ({}, lambda t: t + "colour = 1\n", r"unknown key\(s\) colour; allowed:"),
        (
            {},
            lambda t: t + "[parameters.spin_rate]\nrange = [0, 1]\n",
            "parameters.spin_rate: unknown parameter; allowed: material, d50_m",
        ),
        (
            {},
            lambda t: t + "[parameters.bulk_porosity]\nrange = [0.45, 0.40]\n",
            r"range = \[0.45, 0.4\] is empty: high must exceed low",
        ),
        ({"sampler": "grid"}, None, "the grid sampler needs points = n"),
        ({"sampler": "halton"}, None, "sampler = 'halton' is not one of sobol, lhs, grid"),
        ({"samples": 0}, None, "samples = 0: a positive integer is needed"),
        ({"solver": "cfd"}, None, "solver = 'cfd' is not one of"),
        (
            {},
            lambda t: t.replace("0.085", "0.06"),
            r"sample \d+ \(slide_opening_m=0.0\d+.*below the arching limit 80 mm of wood_12",
        ),
        ({}, lambda t: t + "[numerics]\nmesh = 3\n", "unknown numerics key 'mesh'"),
        (
            {},
            lambda t: t + "[parameters.material]\nvalues = [1, 2]\n",
            "material.values must be material names",
        ),
        (
            {},
            lambda t: t + "[fixed]\nslide_opening_m = 0.1\n",
            "slide_opening_m is both varied and fixed",
        ),
    ],
)
def test_spec_validation_errors(tiny_spec, top, edit, message):
    text = tiny_spec("closed_form", **{"samples": 8, "sampler": "sobol", **top})
    with pytest.raises(SpecError, match=message):
        parse_spec(edit(text) if edit else text)


def test_design_is_deterministic_and_grid_is_a_product(spec, tiny_spec):
    a, b = spec().design(), spec().design()
    assert a == b
    c = parse_spec(tiny_spec("closed_form", seed=4)).design()
    assert a != c
    g = parse_spec(
        tiny_spec("closed_form", samples=None, sampler="grid")
        .replace("range = [0.085, 0.14]", "range = [0.085, 0.14]\npoints = 3")
        .replace("range = [0.0, 0.12]", "values = [0.0, 0.05]")
    )
    assert g.samples == 6 and len({tuple(p.values()) for p in g.design()}) == 6


def test_schema_round_trip_and_values(tmp_path, spec, generate_quietly):
    s = spec()
    ds = generate_quietly(s, tmp_path / "d.h5")
    back = load_dataset(tmp_path / "d.h5")
    assert back.n_samples == 16 and (back.status == OK).all()
    for name in ds.outputs:
        np.testing.assert_array_equal(back.outputs[name], ds.outputs[name])
    assert back.input_order == ["slide_opening_m", "gas_flow_m3_s"]
    assert back.attrs["spec_hash"] == s.hash and back.attrs["base_case_hash"] == s.case.hash
    for key in ("code_version", "git_commit", "created_utc", "host", "spec_toml", "numerics_json"):
        assert key in back.attrs
    # every stored sample equals a direct solve of its case
    cases = s.cases()
    solver = get_solver("closed_form")
    for i in (0, 7, 15):
        direct = solver.solve(cases[i], {}, 0).values
        assert back.case_hash[i] == cases[i].hash
        for name, v in direct.items():
            assert back.outputs[name][i] == pytest.approx(float(v), rel=1e-15)
    # plain h5py reads it too
    with h5py.File(tmp_path / "d.h5") as f:
        assert f.attrs["schema"] == "shaftrom.dataset"
        assert f["outputs/discharge_m3_s"].attrs["unit"] == "m3/s"


def test_failed_sample_recorded_and_sweep_goes_on(tmp_path, tiny_spec, generate_quietly):
    # wood_15 has no measured porosity, so Ergun cannot run for it: those samples fail
    text = tiny_spec("closed_form").replace("0.085", "0.095")
    s = parse_spec(text + '[parameters.material]\nvalues = ["wood_12", "wood_15"]\n')
    ds = generate_quietly(s, tmp_path / "d.h5")
    mats = ds.inputs["material"]
    assert set(mats) == {"wood_12", "wood_15"}
    assert (ds.status[mats == "wood_12"] == OK).all()
    assert (ds.status[mats == "wood_15"] == FAILED).all()
    assert all("bulk porosity not known" in e for e in ds.error[mats == "wood_15"])
    assert np.isnan(ds.outputs["dp_per_m_Pa_m"][mats == "wood_15"]).all()


def test_resume_computes_only_the_rest(tmp_path, monkeypatch, spec, generate_quietly):
    s = spec(n=16)
    calls: list[int] = []
    real = jobs.solve_sample

    def interrupted(index, *a, **k):
        if len(calls) == 6:
            raise KeyboardInterrupt  # the user pressed Ctrl-C during sample 7
        calls.append(index)
        return real(index, *a, **k)

    monkeypatch.setattr(jobs, "solve_sample", interrupted)
    with pytest.raises(KeyboardInterrupt):
        generate_quietly(s, tmp_path / "d.h5")
    part = load_dataset(tmp_path / "d.h5")
    assert sorted(part.indices(OK)) == sorted(calls) and len(calls) == 6
    calls.clear()
    monkeypatch.setattr(
        jobs, "solve_sample", lambda index, *a, **k: (calls.append(index), real(index, *a, **k))[1]
    )
    full = generate_quietly(s, tmp_path / "d.h5")
    assert sorted(calls) == sorted(set(range(16)) - set(part.indices(OK)))
    assert (full.status == OK).all()
    # a third run has nothing to do
    calls.clear()
    generate_quietly(s, tmp_path / "d.h5")
    assert calls == []
    # another spec must not write into this file
    with pytest.raises(Exception, match="made by another spec"):
        generate_quietly(spec(n=32), tmp_path / "d.h5")


@pytest.mark.parametrize("workers", [0, 2])
def test_sigkill_loses_no_finished_sample(tmp_path, workers, tiny_spec, generate_quietly):
    n = 600
    spec_file = tmp_path / "spec.toml"
    text = tiny_spec("closed_form", samples=n, sampler="lhs")
    spec_file.write_text(text)
    out = tmp_path / "d.h5"
    cmd = [
        sys.executable,
        "-m",
        "rom",
        "dataset",
        "generate",
        str(spec_file),
        "--out",
        str(out),
        "--workers",
        str(workers),
        "--no-progress",
    ]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    seen = 0
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                with h5py.File(out, "r") as f:
                    seen = int((f["samples/status"][...] == OK).sum())
            except (OSError, KeyError):
                pass  # not created yet
            if seen >= 50:
                break
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert seen >= 50, "the job should have committed samples before the kill"
    ds = load_dataset(out)  # readable after SIGKILL
    ok = ds.status == OK
    assert ok.sum() >= seen  # nothing committed before the kill is lost
    assert ok.sum() < n, "killed before the end"
    assert np.isfinite(ds.outputs["discharge_m3_s"][ok]).all()
    assert np.isnan(ds.outputs["discharge_m3_s"][ds.status == MISSING]).all()
    # resuming finishes the rest, and the result equals an uninterrupted serial run
    subprocess.run(
        [*cmd[:-3], "--workers", "0", "--no-progress"], check=True, capture_output=True, timeout=300
    )
    done = load_dataset(out)
    assert (done.status == OK).all()
    assert not list(tmp_path.glob(".d.h5.*.tmp"))
    ref = generate_quietly(parse_spec(text), tmp_path / "ref.h5")
    np.testing.assert_array_equal(done.outputs["dp_per_m_Pa_m"], ref.outputs["dp_per_m_Pa_m"])


def test_nonfinite_and_negative_outputs_are_failed_samples(spec, tmp_path, monkeypatch):
    """A solver that returns an infinite pressure drop or a negative discharge for some samples
    (fault injected around the real closed-form solver): those samples are failed with the
    reason, their outputs NaN, the others ok and equal to the real solver's."""
    from dataclasses import replace

    from rom.sweeps import solvers

    real = solvers.ClosedFormSolver.solve

    def faulty(self, case, numerics, seed):
        out = real(self, case, numerics, seed)
        values = dict(out.values)
        if case.operating.gas_flow_m3_s > 0.09:
            values["dp_per_m_Pa_m"] = np.asarray(np.inf)
        elif case.operating.slide_opening_m > 0.125:
            values["discharge_m3_s"] = np.asarray(-1e-3)
        return replace(out, values=values)

    monkeypatch.setattr(solvers.ClosedFormSolver, "solve", faulty)
    s = spec()
    ds = jobs.generate(s, tmp_path / "d.h5", workers=0, progress=False, log=lambda m: None)
    gas, opening = ds.inputs["gas_flow_m3_s"], ds.inputs["slide_opening_m"]
    inf_rows = gas > 0.09
    neg_rows = ~inf_rows & (opening > 0.125)
    assert inf_rows.any() and neg_rows.any() and (~inf_rows & ~neg_rows).any()
    np.testing.assert_array_equal(ds.status == FAILED, inf_rows | neg_rows)
    assert all("dp_per_m_Pa_m = inf is not finite" in e for e in ds.error[inf_rows])
    assert all("discharge_m3_s = -0.001 is negative" in e for e in ds.error[neg_rows])
    assert np.isnan(ds.outputs["discharge_m3_s"][inf_rows | neg_rows]).all()
    monkeypatch.setattr(solvers.ClosedFormSolver, "solve", real)
    ok = np.flatnonzero(ds.status == OK)
    cases = s.cases()
    for i in ok[:3]:
        want = real(get_solver("closed_form"), cases[i], {}, 0).values["discharge_m3_s"]
        assert ds.outputs["discharge_m3_s"][i] == float(want)


def test_spec_caps_and_ranges_name_the_field_that_lifts_them(spec, tiny_spec):
    """Problem-size caps say the cap and the [limits] field; lifting it admits the spec;
    physical numerics outside their range are refused at parse time."""
    with pytest.raises(
        SpecError, match=r"cap of 100000; lift it with \[limits\] samples = 100000000"
    ):
        parse_spec(tiny_spec("closed_form", samples=10**8))
    with pytest.raises(SpecError, match="samples = 8 is more than the cap of 4"):
        parse_spec(tiny_spec("closed_form", samples=8) + "\n[limits]\nsamples = 4\n")
    ok = parse_spec(tiny_spec("closed_form", samples=8) + "\n[limits]\nsamples = 8\n")
    assert ok.samples == 8 and dict(ok.limits)["samples"] == 8
    assert "[limits]" not in parse_spec(tiny_spec("closed_form")).to_toml()
    with pytest.raises(SpecError, match=r"Beverloo discharge coefficient C\) is outside"):
        parse_spec(tiny_spec("closed_form") + "\n[numerics]\nbeverloo_c = 5.0\n")
    with pytest.raises(SpecError, match=r"\[fixed\] must be a table"):
        parse_spec(tiny_spec("closed_form", samples=16).replace("seed = 3", "seed = 3\nfixed = 3"))

"""The FEM as a dataset solver: a tiny real sweep through the job runner."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rom.sweeps.spec import parse_spec
from rom.sweeps.store import OK


def test_fem_sweep_outputs_and_provenance(tmp_path, tiny_spec, generate_quietly):
    spec = parse_spec(tiny_spec("fem"))
    ds = generate_quietly(spec, tmp_path / "fem.h5")
    assert (ds.status == OK).all(), ds.error
    prof = ds.outputs["profiles_m_s"]
    assert prof.shape == (3, 4, len(ds.grids["x_m"]))
    # the imposed discharge passes every level: within 3 % on this coarse mesh (finer meshes
    # are checked in tests/fem_core)
    assert np.all(ds.outputs["continuity_error"] < 0.03)
    q = spec.case.operating.discharge_rate_m3_s
    np.testing.assert_allclose(ds.outputs["discharge_m3_s"], q)
    # descent is downward and of the order of the mean surface descent q / (W D)
    mean_descent = q / (1.2 * 0.3)
    assert np.nanmax(prof) < 10 * mean_descent and np.nanmedian(prof) > 0.2 * mean_descent
    # more gas, more pressure drop (Ergun: monotonic in the flow)
    order = np.argsort(ds.inputs["gas_flow_m3_s"])
    assert np.all(np.diff(ds.outputs["dp_total_Pa"][order]) > 0)
    prov = json.loads(ds.provenance[0])
    assert len(prov["mesh_hash"]) == 64 and int(prov["dofs"]) > 1000
    assert prov["yield_pressure"] == "solved" and prov["adaptation"] == ""
    # the RTD quantiles bracket the median and come with the mean
    p10, p50, p90 = (ds.outputs[f"rtd_p{p}_s"] for p in (10, 50, 90))
    assert np.all((p10 < p50) & (p50 < p90))
    assert np.all((p10 < ds.outputs["rtd_mean_s"]) & (ds.outputs["rtd_mean_s"] < p90))


def test_fem_solver_numerics_yield_pressure_and_adaptation(tmp_path):
    from rom.case.defaults import demonstrator_case
    from rom.sweeps.solvers import get_solver

    solver = get_solver("fem")
    with pytest.raises(ValueError, match="yield_pressure"):
        solver.check_numerics({"yield_pressure": "janssen"})
    with pytest.raises(ValueError, match="adapt_cycles"):
        solver.check_numerics({"adapt_cycles": 9})
    numerics = {"mesh_size_m": 0.15, "yield_pressure": "lithostatic", "adapt_cycles": 1}
    solver.check_numerics(numerics)
    out = solver.solve(demonstrator_case(), numerics, seed=0)
    assert out.provenance["yield_pressure"] == "lithostatic"
    adaptation = json.loads(out.provenance["adaptation"])
    assert adaptation["cycles"] == 1 and len(adaptation["dofs"]) == 2
    assert adaptation["dofs"][1] > adaptation["dofs"][0]  # the remeshing refined
    assert float(out.values["continuity_error"]) < 0.03

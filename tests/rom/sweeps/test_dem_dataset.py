"""The DEM tube discharge as a dataset solver (slow: a real discharge per sample)."""

from __future__ import annotations

import pytest

from rom.sweeps.spec import parse_spec
from rom.sweeps.store import OK


def test_dem_spec_is_validated(tiny_spec):
    from rom.sweeps.spec import SpecError

    with pytest.raises(SpecError, match="unknown numerics key 'steps'"):
        parse_spec(tiny_spec("dem_tube") + "steps = 3.0\n")


@pytest.mark.slow
def test_dem_tube_sweep(tmp_path, tiny_spec, generate_quietly):
    ds = generate_quietly(parse_spec(tiny_spec("dem_tube")), tmp_path / "dem.h5")
    assert (ds.status == OK).all(), ds.error
    q = ds.outputs["mass_flow_kg_s"]
    # larger orifice, larger flow; both of the order of the measured 0.66-1.49 kg/s
    order = ds.inputs["slide_opening_m"].argsort()
    assert q[order][1] > q[order][0] > 0.2

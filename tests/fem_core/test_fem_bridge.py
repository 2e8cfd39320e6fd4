"""The one-way case -> fem_core translation (rom/fem_bridge.py)."""

from __future__ import annotations

import pytest

from fem_core.domain import GAS_INLET, OUTLET, TOP
from rom.defaults import demonstrator_case
from rom.fem_bridge import fem_inputs, shaft_domain


def test_demonstrator_translation() -> None:
    case = demonstrator_case()
    inputs = fem_inputs(case)
    geo, op = case.geometry, case.operating
    ((a, b),) = inputs.domain.segments(OUTLET)
    assert b[0] - a[0] == pytest.approx(op.slide_opening_m)
    assert len(inputs.domain.segments(GAS_INLET)) == len(geo.gas_inlets)
    (top,) = inputs.domain.segments(TOP)
    assert top[0][1] == pytest.approx(geo.fill_height_m)
    assert inputs.solid.outlet_flux_m2_s * geo.depth_m == pytest.approx(inputs.discharge_m3_s)
    assert len(inputs.domain.circles) == len(geo.cylinders)
    assert inputs.domain.area_m2 < geo.width_m * geo.fill_height_m
    assert [n for n, _ in inputs.levels] == [lv.name for lv in geo.evaluation_levels]


def test_full_gap_opening_has_no_gate_wall() -> None:
    geo = demonstrator_case().geometry
    domain = shaft_domain(geo, geo.hopper_outlet_width_m)
    ((a, b),) = domain.segments(OUTLET)
    assert b[0] - a[0] == pytest.approx(geo.hopper_outlet_width_m)
    assert len(set(domain.vertices)) == len(domain.vertices)

"""The case model: defaults, TOML round trip, hash, and each class of bad input with its message."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from rom.case import (
    Case,
    CaseError,
    ChristmasTree,
    Cylinder,
    GasInlet,
    Material,
    OperatingPoint,
    QuantilePSD,
    ShaftGeometry,
    TablePSD,
    TubeGeometry,
)
from rom.case.codec import CaseFormatError
from rom.case.defaults import demonstrator_case, tube_case
from rom.measured import builtin_material


def test_demonstrator_defaults_and_levels():
    c = demonstrator_case()
    g = c.geometry
    assert (g.height_m, g.width_m, g.depth_m, g.fill_height_m) == (2.9, 1.2, 0.3, 2.3)
    levels = {lv.name: lv.z_m for lv in g.evaluation_levels}
    cyl, tree = g.cylinders[0], g.christmas_tree
    assert levels["level_1"] == pytest.approx(cyl.z_m + cyl.radius_m + 0.10)
    assert levels["level_2"] == pytest.approx(cyl.z_m)
    assert levels["level_3"] == pytest.approx(tree.top_z_m + 0.10)
    assert levels["level_4"] == pytest.approx(tree.top_z_m)
    # levels ordered from the top down, all inside the bed
    zs = [lv.z_m for lv in g.evaluation_levels]
    assert zs == sorted(zs, reverse=True) and zs[0] < g.fill_height_m
    # hopper geometry is consistent: panels meet the walls at the hopper height
    assert g.half_width_at(g.hopper_height_m) == pytest.approx(0.5 * g.width_m)
    assert g.half_width_at(0.0) == pytest.approx(0.5 * g.hopper_outlet_width_m)
    # gas properties computed, not typed
    assert c.operating.gas_density_kg_m3 == pytest.approx(1.2041, rel=1e-3)


def test_toml_round_trip_and_stable_hash(tmp_path):
    c = demonstrator_case()
    path = c.save(tmp_path / "case.toml")
    back = Case.load(path)
    assert back == c
    assert back.hash == c.hash
    # equal content built independently hashes equally; any change changes the hash
    assert demonstrator_case().hash == c.hash
    moved = c.with_(operating=replace(c.operating, slide_opening_m=0.10))
    assert moved.hash != c.hash
    t = tube_case("wood_12", 0.106)
    assert Case.from_toml(t.to_toml()) == t


def test_toml_unknown_missing_and_wrong_type(tmp_path):
    text = demonstrator_case().to_toml()
    with pytest.raises(
        CaseFormatError, match=r"material\.rheology: unknown key\(s\) slip; allowed:"
    ):
        Case.from_toml(text.replace("wall_slip_length_m =", "slip ="))
    with pytest.raises(CaseFormatError, match=r"geometry\.height_m: expected a number"):
        Case.from_toml(text.replace("height_m = 2.9", 'height_m = "tall"'))
    with pytest.raises(CaseFormatError, match=r"material\.d50_m: required key is missing"):
        Case.from_toml(text.replace("d50_m = 0.0143\n", ""))
    with pytest.raises(CaseFormatError, match="kind = 'silo' is not one of"):
        Case.from_toml(text.replace('kind = "shaft"', 'kind = "silo"'))
    with pytest.raises(CaseFormatError, match="not valid TOML"):
        Case.from_toml("name = ")
    with pytest.raises(CaseFormatError, match="does not exist"):
        Case.load(tmp_path / "nope.toml")


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: replace(builtin_material("clay"), d50_m=-0.001), r"d50_m = -0.001 m is outside"),
        (
            lambda: replace(builtin_material("clay"), bulk_porosity=0.9),
            r"bulk_porosity = 0.9 is outside the allowed range \(0.2, 0.8\]",
        ),
        (lambda: replace(builtin_material("clay"), sphericity=1.2), r"sphericity = 1.2 is outside"),
        (
            lambda: replace(builtin_material("clay"), particle_density_kg_m3=0.0),
            "particle_density_kg_m3 = 0 kg/m3",
        ),
        (
            lambda: OperatingPoint(gas_temperature_K=-5.0),
            r"gas_temperature_K = -5 K is outside the allowed range \(170, 1900\] K",
        ),
        (lambda: OperatingPoint(gas_flow_m3_s=-0.1), "gas_flow_m3_s = -0.1 m3/s"),
        (lambda: OperatingPoint(slide_opening_m=0.0), "slide_opening_m = 0 m"),
        (lambda: ShaftGeometry(hopper_panel_angle_rad=math.pi), "hopper_panel_angle_rad"),
        (lambda: ShaftGeometry(fill_height_m=3.5), r"fill_height_m = 3.5 m is outside"),
        (lambda: TubeGeometry(tap_heights_m=(1.2, 0.2)), "strictly increasing"),
        (lambda: QuantilePSD(d50_m=0.01, d10_m=0.012, d90_m=0.02), r"d10_m = 0.012 m is outside"),
        (lambda: TablePSD(sizes_m=(0.01, 0.02), mass_fractions=(0.5, 0.6)), "must sum to 1"),
        (lambda: GasInlet(side="front", z_bottom_m=0.9, z_top_m=1.0), "GasInlet.side = 'front'"),
    ],
)
def test_non_physical_values_name_field_and_range(build, message):
    with pytest.raises(CaseError, match=message):
        build()


def test_opening_below_arching_limit():
    # measured tube limit of DR pellets: 100 mm (minimum_openings.csv)
    with pytest.raises(
        CaseError,
        match=r"below the arching limit 100 mm of dr_pellet for a circle outlet \(measured",
    ):
        tube_case("dr_pellet", 0.090)
    tube_case("dr_pellet", 0.100)  # at the limit is allowed
    # clay has no measured limit: rule 6 d for a circle, half that for the demonstrator slot
    clay = builtin_material("clay")
    base = demonstrator_case()
    with pytest.raises(
        CaseError,
        match=r"arching limit 17.7 mm of clay for a slot outlet \(0.5 x circle, rule D_min = 6 d\)",
    ):
        base.with_(material=clay, operating=replace(base.operating, slide_opening_m=0.015))
    base.with_(material=clay, operating=replace(base.operating, slide_opening_m=0.052))
    # wood at the demonstrator's 60 mm slot is above half the 80 mm tube limit
    base.with_(
        material=builtin_material("wood_12"),
        operating=replace(base.operating, slide_opening_m=0.060),
    )


def test_opening_larger_than_gap_and_particles_too_large():
    base = demonstrator_case()
    with pytest.raises(CaseError, match=r"exceeds the hopper bottom gap"):
        base.with_(operating=replace(base.operating, slide_opening_m=0.25))
    big = Material(name="big", d50_m=0.021, particle_density_kg_m3=2000.0, bulk_porosity=0.4)
    with pytest.raises(
        CaseError, match=r"largest particle 21 mm: the demonstrator takes particles below 20 mm"
    ):
        base.with_(material=big)
    # d90 counts: a d50 of 16 mm with d90 of 22 mm is refused as well
    psd = QuantilePSD(d50_m=0.016, d10_m=0.011, d90_m=0.022)
    broad = Material(name="broad", d50_m=0.016, size_distribution=psd)
    with pytest.raises(CaseError, match="largest particle 22 mm"):
        base.with_(material=broad)


def test_internals_overlapping_walls_or_each_other():
    with pytest.raises(CaseError, match=r"cylinders\[0\].*overlaps a wall"):
        ShaftGeometry(cylinders=(Cylinder(0.55, 1.2, 0.15),))
    with pytest.raises(CaseError, match=r"centre lies outside"):
        ShaftGeometry(cylinders=(Cylinder(0.9, 1.2, 0.15),))
    with pytest.raises(CaseError, match=r"cylinders\[1\].*overlaps ShaftGeometry.cylinders\[0\]"):
        ShaftGeometry(cylinders=(Cylinder(0.0, 1.2, 0.2), Cylinder(0.1, 1.25, 0.2)))
    with pytest.raises(CaseError, match=r"christmas_tree.*(touches|crosses) a wall"):
        ShaftGeometry(christmas_tree=ChristmasTree(base_z_m=0.3, height_m=0.3, base_width_m=0.7))
    with pytest.raises(CaseError, match=r"christmas_tree overlaps ShaftGeometry.cylinders\[0\]"):
        ShaftGeometry(cylinders=(Cylinder(0.0, 0.65, 0.2),))
    with pytest.raises(CaseError, match="reaches above the bed surface"):
        ShaftGeometry(cylinders=(Cylinder(0.0, 2.25, 0.15),))


def test_sauter_diameter_from_psd():
    # log-normal: sigma = ln(d90/d10)/(2*1.28155); d32 = d50 exp(-sigma^2/2)
    psd = QuantilePSD(d50_m=0.0143, d10_m=0.010, d90_m=0.018)
    sigma = math.log(1.8) / (2 * 1.2815515655446004)
    assert psd.sauter_diameter_m == pytest.approx(0.0143 * math.exp(-0.5 * sigma**2), rel=1e-12)
    assert QuantilePSD(d50_m=0.0143, d32_m=0.0131).sauter_diameter_m == 0.0131
    # table: 1 / (0.5/0.01 + 0.5/0.02) = 0.013333
    t = TablePSD(sizes_m=(0.01, 0.02), mass_fractions=(0.5, 0.5))
    assert t.sauter_diameter_m == pytest.approx(0.0133333, rel=1e-5)
    m = Material(name="m", d50_m=0.0143, sphericity=0.9, size_distribution=psd)
    assert m.effective_diameter_m == pytest.approx(0.9 * psd.sauter_diameter_m)

"""The demonstrator as data: geometry sources, rig operating points, wall friction, and the
required keys of a case file."""

from __future__ import annotations

import math

import pytest

from rom.case import Case, CaseError
from rom.case.codec import CaseFormatError
from rom.case.defaults import demonstrator_case, rig_materials, rig_operating_point
from rom.case.walls import WALL_KINDS, WallFriction, builtin_wall_friction


@pytest.mark.parametrize(
    ("material", "opening_m", "discharge_dm3_s"),
    [("dr_pellet", 0.106, 3.2), ("clay", 0.052, 1.6), ("wood_12", 0.060, 1.22)],
)
def test_each_material_has_its_own_rig_operating_point(material, opening_m, discharge_dm3_s):
    case = demonstrator_case(material)
    assert case.material.name == material and material.split("_")[0] in case.name
    assert case.operating.slide_opening_m == pytest.approx(opening_m)
    assert case.operating.discharge_rate_m3_s * 1e3 == pytest.approx(discharge_dm3_s, rel=0.02)
    assert dict(case.operating.sources)["discharge_rate_m3_s"]


def test_the_case_reports_which_geometry_values_are_assumed():
    geo = demonstrator_case().geometry
    assumed = set(geo.assumed_geometry())
    assert {"hopper_panel_angle_rad", "cylinders", "christmas_tree"} <= assumed
    assert not {"width_m", "depth_m", "height_m"} & assumed
    assert geo.source("width_m").startswith("published")
    # the inferred constraint: the hopper top lies at or below level 3 (equal free widths)
    level_3 = dict((lv.name, lv.z_m) for lv in geo.evaluation_levels)["level_3"]
    assert geo.hopper_height_m <= level_3


def test_builtin_wall_friction_is_marked_assumed():
    walls = builtin_wall_friction("dr_pellet")
    assert walls.assumed() == WALL_KINDS
    assert all(0.0 < walls.coefficient(k) < 1.0 for k in WALL_KINDS)
    assert walls.source("plates").startswith("assumed: acrylic")
    with pytest.raises(CaseError, match="no built-in wall friction"):
        builtin_wall_friction("no_such_material")
    with pytest.raises(CaseError, match="side_wall_rad"):
        WallFriction(math.radians(70), 0.3, 0.3, 0.3, 0.3)


def test_unknown_rig_material_is_refused():
    assert "wood_15" not in rig_materials()
    with pytest.raises(CaseError, match="no operating point"):
        rig_operating_point("wood_15")


def test_demonstrator_round_trips_with_walls_and_sources():
    case = demonstrator_case("clay")
    assert Case.from_toml(case.to_toml()) == case


def test_missing_discharge_in_a_shaft_case_file_is_refused():
    text = demonstrator_case().to_toml()
    lines = [ln for ln in text.splitlines() if not ln.startswith("discharge_rate_m3_s")]
    with pytest.raises(CaseFormatError, match="discharge_rate_m3_s: required key is missing"):
        Case.from_toml("\n".join(lines))
    # asking for the Beverloo estimate explicitly is allowed
    at = lines.index("[operating]")
    lines.insert(at + 1, 'discharge_model = "beverloo_slot"')
    case = Case.from_toml("\n".join(lines))
    assert case.operating.discharge_rate_m3_s is None
    assert case.operating.discharge_model == "beverloo_slot"


def test_discharge_model_and_discharge_together_are_refused():
    op = demonstrator_case().operating
    with pytest.raises(CaseError, match="not both"):
        type(op)(slide_opening_m=0.106, discharge_rate_m3_s=3e-3, discharge_model="beverloo_slot")
    with pytest.raises(CaseError, match="discharge_model"):
        type(op)(slide_opening_m=0.106, discharge_model="guess")

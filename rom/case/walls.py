"""Wall friction of the case: a Coulomb wall-friction angle per wall kind, with its source.

The wall-friction angle ``phi_w`` is a property of the pair bulk material / wall material,
measured in a Jenike wall shear test (``tau_w = tan(phi_w) sigma_n``); it is not the DEM
particle-wall friction, which the DEM studies raised to mimic pellet interlocking. The built-in
table ``data/wall_friction.csv`` gives assumed values for the demonstrator (steel sheet walls,
acrylic front and back plates); every value says whether it is "assumed" or "measured".
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from functools import cache
from importlib import resources
from typing import ClassVar

from rom.case.validate import CaseError, check_sources, require

#: Wall kinds of the shaft and the fields that carry their angles.
WALL_KINDS = ("side_wall", "hopper", "internal", "slide", "plates")


@dataclass(frozen=True)
class WallFriction:
    """Coulomb wall-friction angles per wall kind of the shaft [rad], with provenance.

    Parameters
    ----------
    side_wall_rad : float
        Vertical side walls (and the gas-inlet slots in them).
    hopper_rad : float
        Hopper panels.
    internal_rad : float
        Inserts (cylinders, Christmas tree).
    slide_rad : float
        Slide-gate plates between the opening and the hopper gap.
    plates_rad : float
        Front and back plates (the quasi-2D depth-averaged friction).
    plate_friction : bool
        Whether the front/back plate friction acts (True for the real rig).
    sources : tuple of (field, source)
        Provenance; a source starting with "measured" counts as measured, anything else as
        assumed.
    """

    side_wall_rad: float
    hopper_rad: float
    internal_rad: float
    slide_rad: float
    plates_rad: float
    plate_friction: bool = True
    sources: tuple[tuple[str, str], ...] = ()

    LIMIT_DEG: ClassVar[float] = 60.0

    def __post_init__(self) -> None:
        for kind in WALL_KINDS:
            require(
                "WallFriction",
                f"{kind}_rad",
                getattr(self, f"{kind}_rad"),
                0.0,
                math.radians(self.LIMIT_DEG),
                "rad",
                lo_inclusive=True,
                why="wall-friction angles of bulk solids lie well below 60 deg",
            )
        check_sources("WallFriction", self, self.sources)

    def coefficient(self, kind: str) -> float:
        """``mu_w = tan(phi_w)`` of a wall kind (-)."""
        if kind not in WALL_KINDS:
            raise CaseError(f"wall kind {kind!r} is not one of {WALL_KINDS}")
        return math.tan(getattr(self, f"{kind}_rad"))

    def source(self, kind: str) -> str:
        """Provenance of the angle of a wall kind ("unspecified" when none was given)."""
        return dict(self.sources).get(f"{kind}_rad", "unspecified")

    def assumed(self) -> tuple[str, ...]:
        """Wall kinds whose angle is not marked measured."""
        return tuple(k for k in WALL_KINDS if not self.source(k).startswith("measured"))


@cache
def _table() -> dict[str, dict[str, tuple[float, str]]]:
    text = resources.files("rom.case").joinpath("data/wall_friction.csv").read_text("utf-8")
    out: dict[str, dict[str, tuple[float, str]]] = {}
    for row in csv.DictReader(text.splitlines()):
        status = row["status"].strip()
        if status not in ("assumed", "measured"):
            raise CaseError(f"wall_friction.csv: status {status!r} is not assumed or measured")
        source = f"{status}: {row['wall_material']}, {row['source']}"
        out.setdefault(row["material"], {})[row["wall_kind"]] = (float(row["angle_deg"]), source)
    return out


def builtin_wall_friction(material: str) -> WallFriction:
    """The built-in wall-friction angles of a material in the demonstrator.

    Raises
    ------
    CaseError
        If the table has no complete entry for the material.
    """
    table = _table()
    entry = table.get(material)
    if entry is None or set(entry) != set(WALL_KINDS):
        raise CaseError(
            f"no built-in wall friction for material {material!r} (known: "
            f"{', '.join(sorted(table))}); give a [walls] table in the case"
        )
    values = {f"{k}_rad": math.radians(entry[k][0]) for k in WALL_KINDS}
    sources = tuple((f"{k}_rad", entry[k][1]) for k in WALL_KINDS)
    return WallFriction(**values, sources=sources)


__all__ = ["WALL_KINDS", "WallFriction", "builtin_wall_friction"]

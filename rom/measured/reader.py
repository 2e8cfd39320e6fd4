"""The measured-data reader: a folder in the exchange format read into typed, checked data.

A measured-data folder holds one CSV per kind of measurement with a header row, SI units in the
column names (``orifice_diameter_m``), one row per measured point and ``case_id`` unique across
files; ``material`` names a row of ``materials.csv``. This module reads any such folder:

- columns are matched by quantity and unit suffix; other units of the same dimension are
  converted to SI here, at the edge (``orifice_diameter_mm`` is accepted, ``_in`` is refused
  with the allowed units);
- extra columns are kept with each row;
- rows are joined with the materials (``materials.csv``, ``dem_contact_parameters.csv``,
  ``minimum_openings.csv``) into :class:`rom.case.Material` objects;
- data-quality problems (duplicate or conflicting conditions, values that cannot be read,
  implausible values, unknown materials) become :class:`Finding` objects, never crashes.
  Problems of structure (no ``materials.csv``, a required column missing, a unit that is not
  allowed) raise :class:`MeasuredDataError` naming the file and what is allowed.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from rom.case import CaseError, Material
from rom.measured.materials import build_materials
from rom.measured.measurements import (
    check_unique_case_ids,
    read_descent_profiles,
    read_descent_summary,
    read_discharge,
    read_minimum_openings,
    read_pressure_drop,
)
from rom.measured.schema import KINDS, Finding, MeasuredData, MeasuredDataError
from rom.measured.table import read_table


def load_measured(folder: str | Path) -> MeasuredData:
    """Read a measured-data folder in the exchange format.

    Parameters
    ----------
    folder : str or Path
        Folder holding ``materials.csv`` and any of the other known CSV files.

    Returns
    -------
    MeasuredData
        Typed rows in SI units, materials, and the findings.

    Raises
    ------
    MeasuredDataError
        The folder or ``materials.csv`` is missing, or a file lacks a required column or uses a
        unit that is not allowed.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise MeasuredDataError(f"{folder} is not a folder")
    findings: list[Finding] = []
    known = set(KINDS)
    for path in sorted(folder.glob("*.csv")):
        if path.name not in known:
            findings.append(
                Finding(
                    "info",
                    "unknown_file",
                    path.name,
                    "-",
                    f"not a known kind (known: {', '.join(KINDS)}); not read",
                )
            )
    mat_t = read_table(folder, "materials.csv", findings, required_file=True)
    assert mat_t is not None
    contact_t = read_table(folder, "dem_contact_parameters.csv", findings)
    minopen_t = read_table(folder, "minimum_openings.csv", findings)
    materials, notes = build_materials(mat_t, contact_t, minopen_t, findings)
    tables = {
        name: read_table(folder, name, findings)
        for name in (
            "tube_pressure_drop.csv",
            "tube_discharge.csv",
            "shaft_descent_summary.csv",
            "descent_profile.csv",
        )
    }
    pd_t, dis_t, sum_t, prof_t = tables.values()
    data = MeasuredData(
        folder=str(folder),
        materials=materials,
        material_notes=notes,
        pressure_drop=read_pressure_drop(pd_t, materials, findings) if pd_t else (),
        discharge=read_discharge(dis_t, materials, findings) if dis_t else (),
        minimum_openings=read_minimum_openings(minopen_t, materials, findings) if minopen_t else (),
        descent_summary=read_descent_summary(sum_t, materials, findings) if sum_t else (),
        descent_profiles=read_descent_profiles(prof_t, materials, findings) if prof_t else (),
        files=tuple(
            (t.file, len(t.rows))
            for t in (mat_t, contact_t, minopen_t, pd_t, dis_t, sum_t, prof_t)
            if t is not None
        ),
        findings=(),
    )
    check_unique_case_ids([t for t in (pd_t, dis_t, prof_t) if t is not None], findings)
    return MeasuredData(**{**data.__dict__, "findings": tuple(findings)})


def builtin_data() -> MeasuredData:
    """The materials shipped with shaftrom (rom/case/data: copies of the shared measured tables)."""
    with resources.as_file(resources.files("rom.case").joinpath("data")) as path:
        return load_measured(path)


def builtin_material(name: str) -> Material:
    """A built-in material by name (``wood_12``, ``wood_15``, ``clay``, ``dr_pellet``)."""
    mats = builtin_data().materials
    if name not in mats:
        raise CaseError(f"unknown material {name!r}; built-in: {', '.join(sorted(mats))}")
    return mats[name]

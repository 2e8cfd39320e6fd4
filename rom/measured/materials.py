"""Materials of a measured-data folder: tables joined into case materials, contacts checked."""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from importlib import resources

from rom.case import CaseError, ContactParameters, Material, QuantilePSD, Rheology
from rom.measured.schema import Finding
from rom.measured.table import Table

# --------------------------------------------------------------------------------------------
# Materials
# --------------------------------------------------------------------------------------------


def _rheology_defaults() -> dict[str, Rheology]:
    text = resources.files("rom.case").joinpath("data/rheology_defaults.toml").read_text("utf-8")
    out: dict[str, Rheology] = {}
    for name, entry in tomllib.loads(text).items():
        src = entry["source"]
        out[name] = Rheology(
            internal_friction_angle_rad=math.radians(entry["internal_friction_angle_deg"]),
            plastic_viscosity_Pa_s=entry["plastic_viscosity_Pa_s"],
            papanastasiou_m_s=entry["papanastasiou_m_s"],
            wall_slip_length_m=entry["wall_slip_length_m"],
            sources=tuple(
                (k, src)
                for k in (
                    "internal_friction_angle_rad",
                    "plastic_viscosity_Pa_s",
                    "papanastasiou_m_s",
                    "wall_slip_length_m",
                )
            ),
        )
    return out


#: Rheology used for a material without built-in defaults (documented starting point).
GENERIC_RHEOLOGY_SOURCE = "assumed: generic starting point (Rheology defaults), to be calibrated"

PAIRS = {"particle-particle": "contact_pp", "particle-wall": "contact_pw"}


def build_materials(
    mat_t: Table,
    contact_t: Table | None,
    minopen_t: Table | None,
    findings: list[Finding],
) -> tuple[dict[str, Material], dict[str, str]]:
    rheo = _rheology_defaults()
    contacts: dict[str, dict[str, ContactParameters]] = {}
    if contact_t is not None:
        for row in contact_t.rows:
            name, pair = str(row["material"]), str(row["pair"])
            if pair not in PAIRS:
                findings.append(
                    Finding(
                        "warning",
                        "unreadable",
                        contact_t.file,
                        f"line {row['_line']}",
                        f"pair {pair!r} is not one of {', '.join(PAIRS)}; row skipped",
                    )
                )
                continue
            if pair in contacts.get(name, {}):
                findings.append(
                    Finding(
                        "warning",
                        "duplicate",
                        contact_t.file,
                        f"{name} {pair}",
                        "pair given twice; the first row is used",
                    )
                )
                continue
            try:
                cp = ContactParameters(
                    friction=float(row["friction_coefficient"]),
                    collision_time_s=float(row["collision_time"]),
                    restitution=float(row["restitution"]),
                    stiffness_ratio=float(row["stiffness_ratio_kappa"]),
                    rolling_resistance=float(row["rolling_resistance"]),
                    source=str(row["source"] or contact_t.file),
                )
            except CaseError as exc:
                findings.append(
                    Finding(
                        "warning",
                        "implausible",
                        contact_t.file,
                        f"{name} {pair}",
                        f"{exc}; row skipped",
                    )
                )
                continue
            contacts.setdefault(name, {})[pair] = cp
    min_open: dict[str, float] = {}
    if minopen_t is not None:
        for row in minopen_t.rows:
            if row["container"] == "tube" and row["orifice_shape"] == "circle":
                min_open[str(row["material"])] = float(row["minimum_orifice_diameter"])

    materials: dict[str, Material] = {}
    notes: dict[str, str] = {}
    for row in mat_t.rows:
        name = str(row["material"])
        where = name
        if name in materials:
            findings.append(
                Finding(
                    "warning", "duplicate", mat_t.file, where, "material given twice; first kept"
                )
            )
            continue
        src = str(row["source"] or mat_t.file)
        sources: dict[str, str] = {}
        rho_p = row["particle_density"]
        rho_b = row["bulk_density"]
        eps = row["bulk_porosity"]
        if rho_p is not None:
            sources["particle_density_kg_m3"] = src
        if eps is not None:
            sources["bulk_porosity"] = src
        if rho_p is None and rho_b is not None and eps is not None:
            rho_p = float(rho_b) / (1.0 - float(eps))
            sources["particle_density_kg_m3"] = f"derived as bulk_density/(1-porosity) from {src}"
            findings.append(
                Finding(
                    "info",
                    "interpretation",
                    mat_t.file,
                    where,
                    "particle density derived from bulk density and porosity",
                )
            )
        elif eps is None and rho_b is not None and rho_p is not None:
            eps = 1.0 - float(rho_b) / float(rho_p)
            sources["bulk_porosity"] = f"derived as 1 - bulk/particle density from {src}"
            findings.append(
                Finding(
                    "info",
                    "interpretation",
                    mat_t.file,
                    where,
                    "porosity derived from bulk and particle density",
                )
            )
        elif rho_b is not None and rho_p is not None and eps is not None:
            implied = float(rho_p) * (1.0 - float(eps))
            if abs(implied - float(rho_b)) > 0.02 * float(rho_b):
                findings.append(
                    Finding(
                        "warning",
                        "conflict",
                        mat_t.file,
                        where,
                        f"bulk density {rho_b:g} kg/m3 differs from particle density x "
                        f"(1 - porosity) = {implied:.4g} kg/m3 by more than 2 %",
                    )
                )
        missing = [
            label
            for label, value in (("particle density", rho_p), ("bulk porosity", eps))
            if value is None
        ]
        if missing:
            findings.append(
                Finding(
                    "info",
                    "missing",
                    mat_t.file,
                    where,
                    f"{' and '.join(missing)} not measured: models that need them must "
                    f"calibrate or estimate them and say so",
                )
            )
        psd = None
        d10, d90, d32 = row["d10"], row["d90"], row["d32"]
        if d10 is not None or d90 is not None or d32 is not None:
            try:
                psd = QuantilePSD(
                    d50_m=float(row["d50"]),
                    d10_m=None if d10 is None else float(d10),
                    d90_m=None if d90 is None else float(d90),
                    d32_m=None if d32 is None else float(d32),
                )
                sources["size_distribution"] = src
            except CaseError as exc:
                findings.append(
                    Finding(
                        "warning",
                        "implausible",
                        mat_t.file,
                        where,
                        f"size distribution: {exc}; ignored",
                    )
                )
        if row["size_distribution"]:
            sources.setdefault("size_distribution", f"{row['size_distribution']} ({src})")
        sources["d50_m"] = src
        sphericity = 1.0 if row["sphericity"] is None else float(row["sphericity"])
        sources["sphericity"] = src if row["sphericity"] is not None else "assumed spherical"
        cps = contacts.get(name, {})
        if name in min_open:
            sources["minimum_circular_opening_m"] = "minimum_openings.csv"
        rh = rheo.get(name)
        if rh is None:
            rh = Rheology(
                sources=tuple(
                    (k, GENERIC_RHEOLOGY_SOURCE)
                    for k in (
                        "internal_friction_angle_rad",
                        "plastic_viscosity_Pa_s",
                        "papanastasiou_m_s",
                        "wall_slip_length_m",
                    )
                )
            )
        try:
            mat = Material(
                name=name,
                d50_m=float(row["d50"]),
                sphericity=sphericity,
                particle_density_kg_m3=None if rho_p is None else float(rho_p),
                bulk_porosity=None if eps is None else float(eps),
                size_distribution=psd,
                contact_pp=cps.get("particle-particle"),
                contact_pw=cps.get("particle-wall"),
                rheology=rh,
                minimum_circular_opening_m=min_open.get(name),
                sources=tuple(sorted(sources.items())),
            )
        except CaseError as exc:
            findings.append(
                Finding("warning", "implausible", mat_t.file, where, f"{exc}; material skipped")
            )
            continue
        materials[name] = mat
        if row["note"]:
            notes[name] = str(row["note"])
    for name in contacts:
        if name not in materials:
            findings.append(
                Finding(
                    "warning",
                    "unknown_material",
                    "dem_contact_parameters.csv",
                    name,
                    "contact parameters for a material not in materials.csv",
                )
            )
    _check_contacts(materials, findings)
    return materials, notes


def _check_contacts(materials: Mapping[str, Material], findings: list[Finding]) -> None:
    """Rolling lengths larger than the particle radius cannot be lengths: flag them."""
    for name, mat in materials.items():
        radius = 0.5 * mat.d50_m
        for pair, cp in (("particle-particle", mat.contact_pp), ("particle-wall", mat.contact_pw)):
            if cp is None:
                continue
            if cp.rolling_resistance > radius:
                findings.append(
                    Finding(
                        "warning",
                        "implausible",
                        "dem_contact_parameters.csv",
                        f"{name} {pair}",
                        f"rolling_resistance_m = {cp.rolling_resistance:g} m exceeds the particle "
                        f"radius {radius * 1e3:.3g} mm: not plausible as a rolling length; most "
                        f"likely a dimensionless rolling-friction coefficient mu_r "
                        f"(torque = mu_r R F_n)",
                    )
                )

"""Closed-form predictions against the measured tables, row by row.

Each measured point that the closed-form models can address gets one :class:`Comparison` per
model: pressure drop in the tube (Ergun, Eisfeld-Schnitzlein, Di Felice) and discharge through
the tube orifice (Beverloo, as volume flow and, where the bulk density is known, as mass flow).
Measured properties are used as given; a property that was not measured (the porosity of
wood_15) is estimated by a named correlation and the estimate is written into the row's notes.
Nothing is fitted here: these are the uncalibrated baselines whose errors the measured-data loop
starts from.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import asdict, dataclass

import numpy as np

from rom.case import Material
from rom.measured.schema import DischargePoint, MeasuredData, PressureDropPoint
from rom.physics.correlations import (
    BEVERLOO_C,
    BEVERLOO_K,
    bed_reynolds_bfi,
    beverloo_circular,
    di_felice_pressure_gradient,
    dixon_mean_porosity,
    eisfeld_schnitzlein_pressure_gradient,
    ergun_pressure_gradient,
)


@dataclass(frozen=True)
class Comparison:
    """One closed-form prediction of one measured value.

    Attributes
    ----------
    case_id, material : str
        The measured row.
    quantity : str
        ``pressure_gradient`` [Pa/m], ``volume_flow`` [m^3/s] (measured: descent rate times
        tube area) or ``mass_flow`` [kg/s].
    model : str
        ``ergun``, ``eisfeld_schnitzlein``, ``di_felice`` or ``beverloo``.
    measured, predicted : float
        SI values.
    unit : str
        SI unit of both.
    rel_error : float
        ``predicted / measured - 1``.
    conditions : tuple of (name, value)
        The inputs the prediction used (SI).
    notes : str
        Estimates and caveats (e.g. an estimated porosity, gas counterflow not modelled).
    """

    case_id: str
    material: str
    quantity: str
    model: str
    measured: float
    predicted: float
    unit: str
    rel_error: float
    conditions: tuple[tuple[str, float], ...]
    notes: str = ""

    def to_json(self) -> dict[str, object]:
        """Plain dict for JSON output."""
        d = asdict(self)
        d["conditions"] = dict(self.conditions)
        return d


def bed_porosity(
    material: Material, container_diameter_m: float, data: MeasuredData | None = None
) -> tuple[float, str]:
    """Porosity for a packed-bed prediction and how it was obtained.

    In order: the measured bulk porosity; else the porosity implied by the measured interstitial
    air velocity of discharge runs in the same container (``eps = u0 / v_bulk``, the definition
    of the interstitial velocity); else Dixon's wall-effect correlation.
    """
    if material.bulk_porosity is not None:
        return material.bulk_porosity, ""
    if data is not None:
        implied = [
            q.gas_flow_m3_s / q.container_area_m2 / q.air_velocity_in_bulk_m_s
            for q in data.discharge
            if q.material == material.name
            and abs(q.container_diameter_m - container_diameter_m) < 1e-9
            and q.gas_flow_m3_s > 0.0
            and q.air_velocity_in_bulk_m_s
        ]
        if implied:
            eps = float(np.mean(implied))
            return eps, (
                f"porosity not measured: {eps:.4f} implied by the interstitial air velocity of "
                f"{len(implied)} discharge run(s) in the same tube (u0 / v_bulk)"
            )
    eps = dixon_mean_porosity(material.sauter_diameter_m, container_diameter_m)
    return eps, f"porosity not measured: {eps:.4f} estimated by Dixon (1988) for d/D"


def pressure_drop_comparisons(
    point: PressureDropPoint, material: Material, data: MeasuredData | None = None
) -> tuple[Comparison, ...]:
    """Ergun, Eisfeld-Schnitzlein and Di Felice against one measured pressure drop.

    ``data`` (optional) lets a missing porosity be estimated from other measurements.
    """
    eps, note = bed_porosity(material, point.container_diameter_m, data)
    d_eff = material.effective_diameter_m
    rho, mu = point.gas_density_kg_m3, point.gas_viscosity_Pa_s
    u0 = point.superficial_velocity_m_s
    conditions = (
        ("superficial_velocity_m_s", u0),
        ("porosity", eps),
        ("effective_diameter_m", d_eff),
        ("gas_density_kg_m3", rho),
        ("gas_viscosity_Pa_s", mu),
        ("bed_reynolds_bfi", float(bed_reynolds_bfi(u0, material.sauter_diameter_m, eps, rho, mu))),
    )
    preds = {
        "ergun": float(ergun_pressure_gradient(u0, d_eff, eps, rho, mu)),
        "eisfeld_schnitzlein": float(
            eisfeld_schnitzlein_pressure_gradient(
                u0, d_eff, eps, rho, mu, point.container_diameter_m
            )
        ),
        "di_felice": float(di_felice_pressure_gradient(u0, d_eff, eps, rho, mu)),
    }
    return tuple(
        Comparison(
            case_id=point.case_id,
            material=point.material,
            quantity="pressure_gradient",
            model=model,
            measured=point.dp_per_m_Pa_m,
            predicted=pred,
            unit="Pa/m",
            rel_error=pred / point.dp_per_m_Pa_m - 1.0,
            conditions=conditions,
            notes=note,
        )
        for model, pred in preds.items()
    )


def discharge_comparisons(point: DischargePoint, material: Material) -> tuple[Comparison, ...]:
    """Beverloo (C = 0.58, k = 1.5) against one measured orifice discharge."""
    if point.orifice_shape != "circle":
        return ()
    d = material.d50_m
    notes = []
    if point.gas_flow_m3_s > 0.0:
        notes.append("counter-flowing air not in the closed form")
    cond = (
        ("orifice_diameter_m", point.orifice_diameter_m),
        ("particle_diameter_m", d),
        ("beverloo_c", BEVERLOO_C),
        ("beverloo_k", BEVERLOO_K),
        ("gas_flow_m3_s", point.gas_flow_m3_s),
    )
    out = []
    volume = float(beverloo_circular(point.orifice_diameter_m, d, 1.0))
    if point.volume_flow_m3_s:
        out.append(
            Comparison(
                case_id=point.case_id,
                material=point.material,
                quantity="volume_flow",
                model="beverloo",
                measured=point.volume_flow_m3_s,
                predicted=volume,
                unit="m3/s",
                rel_error=volume / point.volume_flow_m3_s - 1.0,
                conditions=cond,
                notes="; ".join(notes),
            )
        )
    rho_b = material.bulk_density_kg_m3
    if rho_b is not None:
        mass = volume * rho_b
        out.append(
            Comparison(
                case_id=point.case_id,
                material=point.material,
                quantity="mass_flow",
                model="beverloo",
                measured=point.mass_flow_kg_s,
                predicted=mass,
                unit="kg/s",
                rel_error=mass / point.mass_flow_kg_s - 1.0,
                conditions=(*cond, ("bulk_density_kg_m3", rho_b)),
                notes="; ".join(notes),
            )
        )
    return tuple(out)


@dataclass(frozen=True)
class BaselineReport:
    """All comparisons of a measured-data folder and the rows that could not be compared."""

    comparisons: tuple[Comparison, ...]
    skipped: tuple[tuple[str, str], ...]

    def mean_abs_rel_error(self) -> dict[str, float]:
        """Mean |relative error| per ``quantity:model`` key."""
        groups: dict[str, list[float]] = defaultdict(list)
        for c in self.comparisons:
            groups[f"{c.quantity}:{c.model}"].append(abs(c.rel_error))
        return {k: float(np.mean(v)) for k, v in sorted(groups.items())}

    def to_json(self) -> dict[str, object]:
        """``{"rows": [...], "mean_abs_rel_error": {...}, "skipped": [...]}``."""
        return {
            "rows": [c.to_json() for c in self.comparisons],
            "mean_abs_rel_error": self.mean_abs_rel_error(),
            "skipped": [{"case_id": cid, "reason": why} for cid, why in self.skipped],
        }


def compare_closed_form(data: MeasuredData) -> BaselineReport:
    """Closed-form predictions for every pressure-drop and discharge row of ``data``."""
    rows: list[Comparison] = []
    skipped: list[tuple[str, str]] = []
    for p in data.pressure_drop:
        mat = data.materials.get(p.material)
        if mat is None:
            skipped.append((p.case_id, f"material {p.material!r} unknown"))
            continue
        rows.extend(pressure_drop_comparisons(p, mat, data))
    for q in data.discharge:
        mat = data.materials.get(q.material)
        if mat is None:
            skipped.append((q.case_id, f"material {q.material!r} unknown"))
            continue
        try:
            got = discharge_comparisons(q, mat)
        except ValueError as exc:
            skipped.append((q.case_id, str(exc)))
            continue
        if not got:
            skipped.append((q.case_id, f"orifice shape {q.orifice_shape!r}: no closed form"))
        rows.extend(got)
    return BaselineReport(tuple(rows), tuple(skipped))

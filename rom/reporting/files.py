"""Result files of single runs: the FEM solve folder and the DEM shaft folder.

The command line only parses and prints; what a run writes (``summary.json``, ``result.h5``,
``solid.vtu`` of a FEM solve; ``profiles.csv``, ``rtd.csv``, ``run.json`` of a DEM shaft run) is
written here, so that a notebook writes the same files as the command.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rom.provenance import write_json

if TYPE_CHECKING:
    from rom.case import Case
    from rom.engines.dem_shaft import DemShaftRun
    from rom.engines.fem_run import FemRun


def _nan_none(values: np.ndarray) -> list[float | None]:
    """JSON has no NaN: points inside internals become null."""
    return [None if np.isnan(v) else float(v) for v in values]


def _profiles(run: FemRun, values: np.ndarray) -> dict[str, dict[str, object]]:
    return {
        name: {"z_m": z, "x_m": run.x_m.tolist(), "v_m_s": _nan_none(values[i])}
        for i, (name, z) in enumerate(run.levels)
    }


#: Scalar summary keys that may be non-finite (NaN when a statistic is undefined, e.g. the
#: residence-time quantiles when too few tracers arrive): written as null and listed in
#: ``non_finite``.
_MAYBE_NON_FINITE = (
    "continuity_error",
    "rtd_mean_s",
    "rtd_cv",
    "rtd_arrived_fraction",
    "rtd_p10_s",
    "rtd_p50_s",
    "rtd_p90_s",
    "stagnant_fraction",
    "fluidised_fraction",
    "max_drag_to_weight",
    "min_mean_stress_Pa",
)


def fem_summary(case: Case, run: FemRun, yield_pressure: str) -> dict[str, object]:
    """The ``summary.json`` of a FEM solve: profiles, discharge, fluxes, residence times, cost.

    ``profiles`` are depth averages, ``profiles_front_plate`` the velocity of the layer at the
    front plate (what video through the plate sees), same structure. Tap pressures of the gas
    solve are ``tap_pressure_Pa`` (formerly ``dp_Pa``, which nothing reads any more). A
    non-finite statistic is written as null and its key listed in ``non_finite``.
    """
    solid, gas = run.solid, run.gas
    geo = case.geometry
    summary: dict[str, object] = {
        "case": case.name,
        "case_hash": case.hash,
        "profiles": _profiles(run, run.profiles_m_s),
        "profiles_front_plate": _profiles(run, run.profiles_front_plate_m_s),
        "walls": run.walls,
        "assumed_geometry": list(getattr(geo, "assumed_geometry", lambda: ())()),
        "discharge_m3_s": run.discharge_m3_s,
        "discharge_source": run.discharge_source,
        "level_flux_m3_s": run.level_flux_m3_s,
        "continuity_error": run.continuity_error,
        "rtd_mean_s": run.rtd_mean_s,
        "rtd_cv": run.rtd_cv,
        "rtd_arrived_fraction": run.rtd_arrived_fraction,
        "rtd_p10_s": run.rtd_p10_s,
        "rtd_p50_s": run.rtd_p50_s,
        "rtd_p90_s": run.rtd_p90_s,
        "stagnant_fraction": run.stagnant_fraction,
        "tensile_fraction": run.tensile_fraction,
        "min_mean_stress_Pa": run.min_mean_stress_Pa,
        "yield_pressure": yield_pressure,
        "iterations": solid.iterations,
        # None: the last stage met the tolerance; else the median change it plateaued at
        "picard_plateau": getattr(solid, "plateau", None),
        "dofs": int(solid.dofs),
        "solid_wall_s": solid.wall_s,
    }
    if run.adaptation is not None:
        summary["adaptation"] = run.adaptation
    if gas is not None:
        # Taps on the axis at the evaluation levels; the bed surface is the 0 Pa reference.
        summary["tap_pressure_Pa"] = run.tap_pressure_Pa
        summary["fluidised_fraction"] = run.fluidised_fraction
        summary["max_drag_to_weight"] = run.max_drag_to_weight
        summary["gas_dofs"] = int(gas.dofs)
        summary["gas_iterations"] = gas.iterations
    summary["wall_s"] = run.wall_s
    summary["non_finite"] = [
        k for k in _MAYBE_NON_FINITE if k in summary and not np.isfinite(float(summary[k]))
    ]
    return summary


def _write_fem_h5(path: Path, case: Case, run: FemRun, summary: dict) -> None:
    import h5py

    solid, gas = run.solid, run.gas
    nodal = solid.system.ub.nodal_dofs
    with h5py.File(path, "w") as h5:
        h5.attrs["case_toml"] = case.to_toml()
        h5.attrs["case_hash"] = case.hash
        h5.attrs["solid_numerics"] = repr(solid.numerics)
        if run.adaptation is not None:
            h5.attrs["adaptation"] = json.dumps(run.adaptation)
        g = h5.create_group("solid")
        g["points_m"] = solid.mesh.p.T
        g["triangles"] = solid.mesh.t.T
        g["velocity_m_s"] = np.stack([solid.velocity[nodal[0]], solid.velocity[nodal[1]]], axis=1)
        g["pressure_Pa"] = solid.pressure
        g["history"] = np.asarray(solid.history)
        g.attrs.update(iterations=solid.iterations, dofs=solid.dofs, wall_s=solid.wall_s)
        pg = h5.create_group("profiles")
        for name, prof in summary["profiles"].items():
            sub = pg.create_group(name)
            sub["x_m"] = np.asarray(prof["x_m"])
            sub["v_m_s"] = np.array([np.nan if v is None else v for v in prof["v_m_s"]])
            front = summary["profiles_front_plate"][name]["v_m_s"]
            sub["v_front_plate_m_s"] = np.array([np.nan if v is None else v for v in front])
            sub.attrs["z_m"] = prof["z_m"]
        if gas is not None:
            gg = h5.create_group("gas")
            gg["pressure_Pa"] = gas.pressure[gas.basis.nodal_dofs[0]]
            gg.attrs.update(iterations=gas.iterations, dofs=gas.dofs, wall_s=gas.wall_s)


def write_fem_run(folder: str | Path, case: Case, run: FemRun, yield_pressure: str) -> dict:
    """Write a FEM solve's summary.json, result.h5 and solid.vtu; return the summary."""
    from fem_core.post import export_vtu

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    summary = fem_summary(case, run, yield_pressure)
    write_json(folder / "summary.json", summary)
    _write_fem_h5(folder / "result.h5", case, run, summary)
    export_vtu(run.solid, folder / "solid.vtu")
    return summary


def write_dem_shaft_run(folder: str | Path, run: DemShaftRun) -> dict:
    """Write a DEM shaft run's profiles.csv, rtd.csv and run.json; return its summary."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with (folder / "profiles.csv").open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["level", "z_m", "x_m", "v_down_m_s", "v_std_m_s"])
        for i, (name, z) in enumerate(run.levels):
            for j, x in enumerate(run.x_m):
                v, s = run.profiles_m_s[i, j], run.profiles_std_m_s[i, j]
                w.writerow([name, f"{z:.6g}", f"{x:.6g}", f"{v:.6g}", f"{s:.6g}"])
    with (folder / "rtd.csv").open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["residence_time_s", "flux_weight"])
        w.writerows(
            [f"{t:.6g}", f"{q:.6g}"] for t, q in zip(run.rtd_times_s, run.rtd_weights, strict=True)
        )
    summary = run.summary()
    write_json(folder / "run.json", summary)
    return summary

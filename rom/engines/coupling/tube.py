"""The tube rig with gas: coupled pressure drop of a settled bed and discharge against air.

Both runs settle the bed of :func:`rom.engines.dem_tube.tube_simulation` with the tube's settle
protocol, then couple the gas on an axisymmetric grid with air entering over the bottom.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

import dem_core as dc
from dem_core.observables import MassFlow, discharged_mass
from rom.case import Case, Material
from rom.engines.coupling.gas import CouplingSettings, GasState
from rom.engines.coupling.grid import CouplingError, GasInflow, tube_grid
from rom.engines.coupling.state import GasCoupling
from rom.engines.dem_tube import DEFAULT_ROLLING_UNIT, bed_porosity, packed_tube
from rom.measured.reader import load_measured
from rom.measured.schema import MeasuredData
from rom.physics.correlations import ergun_pressure_gradient
from rom.provenance import REPO_ROOT, provenance

#: Rows this many mean diameters from the bed's bottom and top are left out of the pressure
#: gradient fit (the floor's and the free surface's porosity layers, and the kernel's reach).
TUBE_FIT_MARGIN_D = 3.0

Progress = Callable[[int, int], None]


def _bed_top(sim: dc.Simulation) -> float:
    alive = sim.array("alive").astype(bool)
    x, r = sim.array("x")[alive], sim.array("radius")[alive]
    return float(np.percentile(x[:, 2] + r, 99.0))


def _tube_coupling(
    case: Case,
    sim: dc.Simulation,
    gas: GasState,
    flow_m3_s: float,
    settings: CouplingSettings,
    cell_d: float,
    n_radial: int,
) -> GasCoupling:
    d50 = case.material.d50_m
    x = sim.array("x")[sim.array("alive").astype(bool)]
    z_top = float(x[:, 2].max()) + 2.0 * d50
    grid = tube_grid(0.5 * case.geometry.inner_diameter_m, 0.0, z_top, cell_d * d50, n_radial)
    return GasCoupling(grid, gas, [GasInflow(flow_m3_s)], settings, case.material.sphericity)


@dataclass(frozen=True)
class TubePressurePoint:
    """Coupled pressure drop at one gas flow, with the closed form and the measurement.

    Attributes
    ----------
    gas_flow_m3_s, superficial_velocity_m_s : float
        Flow [m^3/s] and superficial velocity in the tube [m/s].
    dp_per_m_Pa_m : float
        Pressure gradient of the coupled DEM packing [Pa/m] (linear fit of the row-mean
        pressure over the bed's interior).
    mean_porosity : float
        Fluid-volume mean porosity of the same rows [-].
    ergun_Pa_m : float
        Closed-form Ergun at that mean porosity and the particles' effective diameter [Pa/m].
    measured_Pa_m : float or None
        The measured value at this flow (None where none was measured).
    case_id : str or None
        Measured row.
    momentum_imbalance : float
        Particle force sum against the gas sink [-] (:attr:`CouplingState.momentum_imbalance`).
    bed_lift_m : float
        Rise of the particles' mean height under the coupled flow [m] (> 0: the bed lifts).
    """

    gas_flow_m3_s: float
    superficial_velocity_m_s: float
    dp_per_m_Pa_m: float
    mean_porosity: float
    ergun_Pa_m: float
    measured_Pa_m: float | None
    case_id: str | None
    momentum_imbalance: float
    bed_lift_m: float

    @property
    def ratio_to_ergun(self) -> float:
        """Coupled / closed-form Ergun [-]."""
        return self.dp_per_m_Pa_m / self.ergun_Pa_m

    @property
    def ratio_to_measured(self) -> float | None:
        """Coupled / measured [-] (None without a measurement)."""
        return None if self.measured_Pa_m is None else self.dp_per_m_Pa_m / self.measured_Pa_m


@dataclass(frozen=True)
class TubePressureDrop:
    """Coupled tube-rig pressure drops of one settled DEM packing.

    ``porosity`` is the bed's bulk porosity before the gas (:func:`rom.engines.dem_tube.
    bed_porosity`), ``measured_porosity`` the material's, ``packing`` the packing record.
    """

    material: str
    points: tuple[TubePressurePoint, ...]
    n_particles: int
    bed_height_m: float
    effective_diameter_m: float
    settle_time_s: float
    coupled_time_s: float
    provenance: dict
    porosity: float = float("nan")
    measured_porosity: float | None = None
    packing: dict | None = None

    def as_dict(self) -> dict:
        """JSON-ready dictionary (ratios included); ``rows`` pairs each flow's coupled
        ``predicted_Pa_m`` with its ``measured_Pa_m`` (None where not measured)."""
        pts = []
        for p in self.points:
            d = dict(p.__dict__)
            d.update(ratio_to_ergun=p.ratio_to_ergun, ratio_to_measured=p.ratio_to_measured)
            pts.append(d)
        out = {k: v for k, v in self.__dict__.items() if k != "points"}
        out["points"] = pts
        out["rows"] = [
            {
                "case_id": p.case_id,
                "gas_flow_m3_s": p.gas_flow_m3_s,
                "measured_Pa_m": p.measured_Pa_m,
                "predicted_Pa_m": p.dp_per_m_Pa_m,
                "ratio": p.ratio_to_measured,
            }
            for p in self.points
        ]
        return out


def tube_pressure_drop(
    case: Case,
    flows_m3_s: Sequence[float] | None = None,
    *,
    fill_height_m: float = 0.3,
    settings: CouplingSettings | None = None,
    cell_d: float = 1.0,
    n_radial: int = 1,
    coupled_s: float = 0.05,
    density_kg_m3: float | None = None,
    contact_from: Material | None = None,
    seed: int = 0,
    threads: int = 1,
    measured: MeasuredData | None = None,
    progress: Progress | None = None,
    packing: str = "measured",
    rolling_unit: str = DEFAULT_ROLLING_UNIT,
) -> TubePressureDrop:
    """Pressure drop per metre of a settled DEM packing in the tube, cold air upwards.

    The bed of :func:`rom.engines.dem_tube.tube_simulation` (gate closed) is settled, then for each
    flow (in increasing order, as on the rig) the two-way coupling runs for ``coupled_s`` and
    the pressure gradient is fitted over the bed's interior rows (``TUBE_FIT_MARGIN_D`` mean
    diameters from the floor and the surface). Air enters uniformly over the bottom.

    Parameters
    ----------
    case : rom.case.Case
        A tube case.
    flows_m3_s : sequence of float, optional
        Gas flows [m^3/s] at the case's gas state. Default: the flows of the built-in
        ``tube_pressure_drop.csv`` rows of the case's material in ``measured``, each at its
        measured state.
    fill_height_m : float
        Height of the initial lattice [m] (the settled bed is about 60 % of it).
    settings : CouplingSettings, optional
        Drag model, kernel width, coupling interval.
    cell_d : float
        Grid cell height in mean diameters.
    n_radial : int
        Radial rings of the grid (1: the cross-section mean).
    coupled_s : float
        Simulated coupled time per flow [s].
    density_kg_m3, contact_from, seed, threads
        As in :func:`rom.engines.dem_tube.tube_simulation`.
    measured : rom.measured.MeasuredData, optional
        Measurements to compare with (default: the repository's ``datasets/measured``).
    progress : callable, optional
        ``progress(done, total)`` after each stage (settling, then each flow).
    packing : {"measured", "settle"}
        Bed preparation (:func:`rom.engines.dem_tube.packed_tube`): packed to the material's
        measured bulk porosity (default), or only settled.
    rolling_unit : {"coefficient", "length"}
        How the rolling resistance is read (:func:`rom.engines.dem_tube.contact_law`).
    """
    cfg = settings or CouplingSettings()
    mat = case.material
    if measured is None:
        measured = load_measured(REPO_ROOT / "datasets" / "measured")
    rows = [p for p in measured.pressure_drop if p.material == mat.name]
    if flows_m3_s is None:
        if not rows:
            raise CouplingError(f"no measured pressure drops for {mat.name}: give flows_m3_s")
        runs = [
            (p.gas_flow_m3_s, GasState(p.gas_density_kg_m3, p.gas_viscosity_Pa_s), p)
            for p in sorted(rows, key=lambda p: p.gas_flow_m3_s)
        ]
    else:
        if any(not q > 0.0 for q in flows_m3_s):
            raise CouplingError(f"gas flows must be > 0 m^3/s, got {list(flows_m3_s)}")
        gas = GasState(case.operating.gas_density_kg_m3, case.operating.gas_viscosity_Pa_s)
        runs = []
        for q in sorted(flows_m3_s):
            near = [p for p in rows if abs(p.gas_flow_m3_s - q) <= 0.05 * q]
            runs.append((q, gas, near[0] if near else None))
    total = len(runs) + 1
    setup, packed = packed_tube(
        case,
        packing=packing,
        fill_height_m=fill_height_m,
        density_kg_m3=density_kg_m3,
        contact_from=contact_from,
        seed=seed,
        threads=threads,
        rolling_unit=rolling_unit,
    )
    sim = setup.simulation
    t_settled = sim.time_s
    eps_bed = bed_porosity(sim, 0.5 * case.geometry.inner_diameter_m, mat.d50_m)
    if progress is not None:
        progress(1, total)
    top = _bed_top(sim)
    r = sim.array("radius")
    d_eff = 2.0 * mat.sphericity * float(np.sum(r**3) / np.sum(r**2))  # sphericity x Sauter
    area = case.geometry.cross_section_m2
    points = []
    z_mean0 = float(np.mean(sim.array("x")[:, 2]))
    for k, (q, gas, row) in enumerate(runs):
        coupling = _tube_coupling(case, sim, gas, q, cfg, cell_d, n_radial)
        st = coupling.run(sim, max(1, round(coupled_s / sim.dt)))
        st = coupling.update(sim)
        grid = coupling.grid
        zc = grid.z_centres_m
        margin = TUBE_FIT_MARGIN_D * mat.d50_m
        sel = (zc >= margin) & (zc <= top - margin)
        if np.count_nonzero(sel) < 3:
            raise CouplingError(
                f"bed of {top:.3f} m leaves fewer than 3 grid rows between the {margin:.3f} m "
                "margins: raise fill_height_m or refine cell_d"
            )
        p_row = st.solution.mean_pressure_Pa(grid)
        slope = -float(np.polyfit(zc[sel], p_row[sel], 1)[0])
        vf = grid.fluid_volume_m3()[:, sel]
        eps = float(np.sum(st.field.porosity[:, sel] * vf) / np.sum(vf))
        u = q / area
        erg = float(ergun_pressure_gradient(u, d_eff, eps, gas.density_kg_m3, gas.viscosity_Pa_s))
        points.append(
            TubePressurePoint(
                gas_flow_m3_s=q,
                superficial_velocity_m_s=u,
                dp_per_m_Pa_m=slope,
                mean_porosity=eps,
                ergun_Pa_m=erg,
                measured_Pa_m=None if row is None else row.dp_per_m_Pa_m,
                case_id=None if row is None else row.case_id,
                momentum_imbalance=st.momentum_imbalance,
                bed_lift_m=float(np.mean(sim.array("x")[:, 2])) - z_mean0,
            )
        )
        if progress is not None:
            progress(k + 2, total)
    sim.set_external_force(np.zeros((len(r), 3)))
    return TubePressureDrop(
        material=mat.name,
        points=tuple(points),
        n_particles=sim.n_particles,
        bed_height_m=top,
        effective_diameter_m=d_eff,
        settle_time_s=t_settled,
        coupled_time_s=coupled_s,
        porosity=eps_bed,
        measured_porosity=mat.bulk_porosity,
        packing=None if packed is None else packed.as_dict(),
        provenance=provenance(
            case=case.name,
            case_hash=case.hash,
            fill_height_m=fill_height_m,
            seed=seed,
            threads=threads,
            cell_d=cell_d,
            n_radial=n_radial,
            drag=cfg.drag,
            kernel_width_d=cfg.kernel_width_d,
            interval_steps=cfg.interval_steps,
            max_porosity=cfg.max_porosity,
            tolerance=cfg.tolerance,
            dt_s=sim.dt,
            density_kg_m3=density_kg_m3,
            contact_from=None if contact_from is None else contact_from.name,
            measured_folder=measured.folder,
            packing=packing,
            rolling_unit=rolling_unit,
        ),
    )


@dataclass(frozen=True)
class CoupledDischarge:
    """DEM tube discharge with counter-flowing air (or none).

    Attributes
    ----------
    mass_flow_kg_s : float
        Fitted mass flow after the start-up transient [kg/s].
    gas_flow_m3_s : float
        Counter-flowing air [m^3/s].
    averaged_from_s, averaged_to_s : float
        Fit window after opening [s].
    n_particles : int
    bed_height_m : float
        Settled bed height [m].
    dp_per_m_Pa_m : float
        Mean pressure drop per metre of the bed at the last update [Pa/m] (0 without gas).
    updates : int
        Coupling updates.
    provenance : dict
    porosity : float
        Bulk porosity of the bed before opening [-] (:func:`rom.engines.dem_tube.bed_porosity`).
    measured_porosity : float or None
        The material's measured bulk porosity [-].
    packing : dict or None
        The packing protocol's record (:meth:`rom.engines.settle.PackingResult.as_dict`).
    """

    mass_flow_kg_s: float
    gas_flow_m3_s: float
    averaged_from_s: float
    averaged_to_s: float
    n_particles: int
    bed_height_m: float
    dp_per_m_Pa_m: float
    updates: int
    provenance: dict
    porosity: float = float("nan")
    measured_porosity: float | None = None
    packing: dict | None = None


def tube_discharge_coupled(
    case: Case,
    gas_flow_m3_s: float | None = None,
    *,
    fill_height_m: float = 0.6,
    transient_s: float = 0.5,
    measure_s: float = 1.5,
    preflow_s: float = 0.1,
    settings: CouplingSettings | None = None,
    cell_d: float = 1.5,
    density_kg_m3: float | None = None,
    contact_from: Material | None = None,
    seed: int = 0,
    threads: int = 1,
    progress: Progress | None = None,
    packing: str = "measured",
    rolling_unit: str = DEFAULT_ROLLING_UNIT,
) -> CoupledDischarge:
    """Tube discharge (as :func:`rom.engines.dem_tube.tube_discharge`) with counter-flowing air.

    The bed is settled, the air switched on for ``preflow_s`` with the gate closed, then the
    gate opens and the coupled discharge runs; air enters uniformly over the bottom and leaves
    at the top of the grid (2 mean diameters above the settled bed). A gas flow of 0 runs the
    same loop without coupling (the reference).

    Parameters
    ----------
    case : rom.case.Case
        A tube case; ``gas_flow_m3_s`` defaults to its operating point's.
    progress : callable, optional
        ``progress(done, total)`` per mass sample (40 samples).
    Other parameters as in :func:`tube_pressure_drop` and
    :func:`rom.engines.dem_tube.tube_discharge`.
    """
    cfg = settings or CouplingSettings()
    q = case.operating.gas_flow_m3_s if gas_flow_m3_s is None else float(gas_flow_m3_s)
    if not q >= 0.0:
        raise CouplingError(f"gas flow must be >= 0 m^3/s, got {q}")
    gas = GasState(case.operating.gas_density_kg_m3, case.operating.gas_viscosity_Pa_s)
    setup, packed = packed_tube(
        case,
        packing=packing,
        fill_height_m=fill_height_m,
        density_kg_m3=density_kg_m3,
        contact_from=contact_from,
        seed=seed,
        threads=threads,
        rolling_unit=rolling_unit,
    )
    sim = setup.simulation
    bed = _bed_top(sim)
    eps_bed = bed_porosity(sim, 0.5 * case.geometry.inner_diameter_m, case.material.d50_m)
    coupling = _tube_coupling(case, sim, gas, q, cfg, cell_d, 1) if q > 0.0 else None

    def advance(n: int) -> None:
        if coupling is None:
            sim.run(n)
        else:
            coupling.run(sim, n)

    advance(round(preflow_s / sim.dt))
    t_open = sim.time_s
    sim.set_wall_window(setup.gate_index, 0.0, t_open)
    n_samples = 40
    steps = max(1, round((transient_s + measure_s) / n_samples / sim.dt))
    t = [sim.time_s]
    m = [discharged_mass(sim, 0.0)]
    for k in range(n_samples):
        advance(steps)
        t.append(sim.time_s)
        m.append(discharged_mass(sim, 0.0))
        if progress is not None:
            progress(k + 1, n_samples)
    flow = MassFlow(np.asarray(t) - t_open, np.asarray(m))
    dp = 0.0
    if coupling is not None:
        st = coupling.state(sim)
        p_row = st.solution.mean_pressure_Pa(coupling.grid)
        dp = float(p_row[0] - p_row[-1]) / max(bed, 1e-300)
    return CoupledDischarge(
        mass_flow_kg_s=flow.rate_kg_s(transient_s),
        gas_flow_m3_s=q,
        averaged_from_s=transient_s,
        averaged_to_s=float(flow.time_s[-1]),
        n_particles=int(len(sim.array("x"))),
        bed_height_m=bed,
        dp_per_m_Pa_m=dp,
        updates=0 if coupling is None else coupling.updates,
        porosity=eps_bed,
        measured_porosity=case.material.bulk_porosity,
        packing=None if packed is None else packed.as_dict(),
        provenance=provenance(
            case=case.name,
            case_hash=case.hash,
            gas_flow_m3_s=q,
            fill_height_m=fill_height_m,
            seed=seed,
            threads=threads,
            cell_d=cell_d,
            drag=cfg.drag,
            kernel_width_d=cfg.kernel_width_d,
            interval_steps=cfg.interval_steps,
            preflow_s=preflow_s,
            transient_s=transient_s,
            measure_s=measure_s,
            dt_s=sim.dt,
            inflow="uniform over the tube bottom (assumed)",
            packing=packing,
            rolling_unit=rolling_unit,
        ),
    )

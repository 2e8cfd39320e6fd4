"""The coupled loop: gas forces on the particles and their alternation with DEM steps.

The engines stay independent: :class:`GasCoupling` reads particle arrays from a
:class:`dem_core.Simulation`, solves the gas on its own grid and hands the force back through
the engine's per-particle external-force hook (:meth:`dem_core.Simulation.set_external_force`).
The force on each particle is the *total* fluid force (drag plus the pressure-gradient force
``-V grad p``), so that for a fixed bed the sum over the particles equals the pressure-drop force
on the gas (Newton's third law; the mismatch of moving or polydisperse beds is reported as
:attr:`CouplingState.momentum_imbalance`). Between updates the force is held constant: the
default interval of 50 DEM steps is far shorter than a particle's drag relaxation time (order
``u_mf / g``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

import dem_core as dc
from rom.engines.coupling.gas import (
    CouplingSettings,
    GasSolution,
    GasState,
    _check_drag,
    resistance,
    solve_gas,
)
from rom.engines.coupling.grid import CouplingError, CouplingGrid, GasInflow
from rom.engines.coupling.kernel import PorosityField, porosity_field


def solid_velocity(
    grid: CouplingGrid,
    field_: PorosityField,
    positions_m: np.ndarray,
    velocities_m_s: np.ndarray,
    radii_m: np.ndarray,
) -> np.ndarray:
    """Volume-averaged particle velocity (lateral, z) per cell [m/s], shape (n_lat, n_z, 2)."""
    w = field_.weights
    vol = (4.0 / 3.0) * math.pi * np.asarray(radii_m, dtype=float) ** 3
    v = np.asarray(velocities_m_s, dtype=float)
    v_lat = np.sum(v * grid.lateral_unit(positions_m), axis=1)
    vs = field_.solid_volume_m3.ravel()
    out = np.zeros((vs.size, 2))
    for k, comp in enumerate((v_lat, v[:, 2])):
        out[:, k] = np.divide(w.to_cells(vol * comp), vs, out=np.zeros_like(vs), where=vs > 0.0)
    return out.reshape(*grid.shape, 2)


def particle_forces(
    grid: CouplingGrid,
    field_: PorosityField,
    solution: GasSolution,
    positions_m: np.ndarray,
    velocities_m_s: np.ndarray,
    radii_m: np.ndarray,
    gas: GasState,
    *,
    drag: str = "ergun",
    shape_factor: float = 1.0,
) -> np.ndarray:
    """Total gas force on each particle [N], shape (N, 3), from its own slip velocity.

    For particle i and each cell c it overlaps (kernel weight w_ic), the superficial slip is
    ``U_s = U_c - eps_c v_i`` (``U_c`` the cell's superficial gas velocity turned into 3D with
    the particle's lateral unit vector) and the force ``w_ic V_i / (1 - eps_c) R_i(|U_s|) U_s``:
    the particle's volume share of the bed's momentum sink, with the resistance law of its own
    effective diameter (:func:`resistance`). This is drag plus the pressure-gradient force;
    summed over a fixed bed it equals the gas's pressure-drop force.
    """
    _check_drag(drag)
    w = field_.weights
    x = np.asarray(positions_m, dtype=float)
    v = np.asarray(velocities_m_s, dtype=float)
    r = np.asarray(radii_m, dtype=float)
    i, c = w.particle, w.cell
    eps_cap = solution.porosity.ravel()[c]
    phi = 1.0 - field_.porosity.ravel()[c]
    u = solution.velocity_m_s.reshape(-1, 2)[c]
    e_lat = grid.lateral_unit(x)[i]
    slip = u[:, :1] * e_lat - eps_cap[:, None] * v[i]
    slip[:, 2] += u[:, 1]
    speed = np.sqrt(np.sum(slip**2, axis=1))
    inv_d = 1.0 / (shape_factor * 2.0 * r[i])
    res = resistance(drag, eps_cap, speed, gas, inv_d=inv_d)
    vol = (4.0 / 3.0) * math.pi * r[i] ** 3
    coef = w.weight * vol / phi * res
    f = np.zeros((w.n_particles, 3))
    for k in range(3):
        f[:, k] = np.bincount(i, weights=coef * slip[:, k], minlength=w.n_particles)
    return f


@dataclass(frozen=True, eq=False)
class CouplingState:
    """One coupling update.

    Attributes
    ----------
    time_s : float
        Simulated time of the update [s].
    field : PorosityField
    solution : GasSolution
    forces_N : ndarray, shape (N, 3)
        Force handed to the DEM [N] (zero for removed particles and those off the grid).
    particle_force_N : ndarray, shape (3,)
        Sum of ``forces_N`` [N].
    exchange_N : ndarray, shape (2,)
        Momentum sink of the gas, ``sum_c V_c R_c U_s,c`` (lateral, z) [N]: the force on the
        solids as the gas solve sees it (lateral part 0 for axisymmetric grids).
    """

    time_s: float
    field: PorosityField
    solution: GasSolution
    forces_N: np.ndarray
    particle_force_N: np.ndarray
    exchange_N: np.ndarray

    @property
    def momentum_imbalance(self) -> float:
        """``|F_particles,z - exchange_z| / |exchange_z|`` [-] (Newton's third law check)."""
        ez = float(self.exchange_N[1])
        return abs(float(self.particle_force_N[2]) - ez) / max(abs(ez), 1e-300)


@dataclass
class GasCoupling:
    """Gas-solid coupling of a :class:`dem_core.Simulation` on a grid.

    Parameters
    ----------
    grid : CouplingGrid
        Must cover the particles to couple (particles outside its z range get no gas force,
        e.g. those discharged below the orifice).
    gas : GasState
    inflows : sequence of GasInflow
    settings : CouplingSettings
    shape_factor : float
        Effective diameter over DEM diameter, ``d_eff = shape_factor * 2 r``: the sphericity of
        the real particles (divided by the coarse-graining factor for coarse-grained spheres,
        so that the drag per unit bed volume stays that of the real bed).
    """

    grid: CouplingGrid
    gas: GasState
    inflows: Sequence[GasInflow]
    settings: CouplingSettings = field(default_factory=CouplingSettings)
    shape_factor: float = 1.0
    updates: int = 0

    def __post_init__(self) -> None:
        if not 0.0 < self.shape_factor <= 1.0:
            raise CouplingError(
                f"shape_factor (sphericity) must lie in (0, 1], got {self.shape_factor}"
            )
        self.inflows = tuple(self.inflows)

    def coupled_mask(self, sim: dc.Simulation) -> np.ndarray:
        """Live particles inside the grid's z range (the ones that feel the gas)."""
        x = sim.array("x")
        z0, z1 = self.grid.z_edges_m[0], self.grid.z_edges_m[-1]
        return sim.array("alive").astype(bool) & (x[:, 2] >= z0) & (x[:, 2] <= z1)

    def state(self, sim: dc.Simulation) -> CouplingState:
        """Porosity, gas flow and particle forces for the current particle state."""
        x, v, r = sim.array("x"), sim.array("v"), sim.array("radius")
        mask = self.coupled_mask(sim)
        if not np.any(mask):
            raise CouplingError("no live particle inside the coupling grid")
        width = self.settings.kernel_width_d * 2.0 * float(np.mean(r[mask]))
        fld = porosity_field(self.grid, x, r, width, mask)
        vs = solid_velocity(self.grid, fld, x, v, r)
        sol = solve_gas(
            self.grid,
            fld,
            self.gas,
            self.inflows,
            self.settings,
            solid_velocity_m_s=vs,
            shape_factor=self.shape_factor,
        )
        f = particle_forces(
            self.grid,
            fld,
            sol,
            x,
            v,
            r,
            self.gas,
            drag=self.settings.drag,
            shape_factor=self.shape_factor,
        )
        f[~mask] = 0.0
        eps = sol.porosity
        u = sol.velocity_m_s - eps[..., None] * vs
        sink = (self.grid.fluid_volume_m3() * sol.resistance_Pa_s_m2)[..., None] * u
        sink[fld.solid_volume_m3 <= 0.0] = 0.0  # cells without grains exchange nothing
        exch = sink.reshape(-1, 2).sum(axis=0)
        if self.grid.kind == "axisymmetric":
            exch[0] = 0.0
        return CouplingState(sim.time_s, fld, sol, f, f.sum(axis=0), exch)

    def update(self, sim: dc.Simulation) -> CouplingState:
        """Compute the state and hand the forces to the simulation."""
        st = self.state(sim)
        sim.set_external_force(st.forces_N)
        self.updates += 1
        return st

    def run(
        self,
        sim: dc.Simulation,
        n_steps: int,
        on_update: Callable[[CouplingState], None] | None = None,
    ) -> CouplingState | None:
        """Advance ``n_steps`` DEM steps, updating the gas force every ``interval_steps``.

        The forces are updated before each interval (so the first interval already feels the
        gas); returns the last state (None if ``n_steps`` <= 0).
        """
        done, last = 0, None
        k = self.settings.interval_steps
        while done < n_steps:
            last = self.update(sim)
            if on_update is not None:
                on_update(last)
            m = min(k, n_steps - done)
            sim.run(m)
            done += m
        return last

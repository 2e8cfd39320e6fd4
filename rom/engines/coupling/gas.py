"""The finite-volume gas solve of the coupling: Darcy-Forchheimer flow through a porosity field.

Steady ``-grad p = R(eps, d, |U_s|) U_s`` with the superficial slip ``U_s = U - eps v_s`` on
the coupling grid, Picard iteration on the resistance. The gas is quasi-steady (its transit time
through a bed is milliseconds, its inertia negligible against the bed's resistance), without
weight, buoyancy or wall shear. The resistance law (:func:`resistance`) is Ergun's or Di
Felice's, evaluated per cell with the volume-weighted means of the particles' 1/d and 1/d^2;
porosity is capped at ``CouplingSettings.max_porosity`` so that empty cells keep the linear
system regular.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from rom.engines.coupling.grid import CouplingError, CouplingGrid, GasInflow
from rom.engines.coupling.kernel import MIN_OPEN_FRACTION, PorosityField
from rom.physics.correlations import ERGUN_INERTIAL, ERGUN_VISCOUS, di_felice_drag

#: Drag models of :func:`resistance` and :func:`rom.engines.coupling.state.particle_forces`.
DRAG_MODELS = ("ergun", "di_felice")
#: Slip speed [m/s] below which the resistance laws are evaluated at this value (their limit).
MIN_SLIP_M_S = 1e-9


@dataclass(frozen=True)
class GasState:
    """Gas density [kg/m^3] and dynamic viscosity [Pa s] (from :mod:`rom.physics.gas` for air)."""

    density_kg_m3: float
    viscosity_Pa_s: float

    def __post_init__(self) -> None:
        if not self.density_kg_m3 > 0.0 or not self.viscosity_Pa_s > 0.0:
            raise CouplingError(
                f"gas density and viscosity must be > 0, got {self.density_kg_m3} kg/m^3, "
                f"{self.viscosity_Pa_s} Pa s"
            )


def _check_drag(drag: str) -> None:
    if drag not in DRAG_MODELS:
        raise CouplingError(f"drag model {drag!r} unknown; allowed: {', '.join(DRAG_MODELS)}")


def resistance(
    drag: str,
    eps: np.ndarray,
    slip_m_s: np.ndarray,
    gas: GasState,
    *,
    inv_d: np.ndarray,
    inv_d2: np.ndarray | None = None,
) -> np.ndarray:
    """Bed resistance ``R`` [Pa s/m^2] with ``-grad p = R U_s`` (force on the solids per volume).

    Parameters
    ----------
    drag : {"ergun", "di_felice"}
        ``ergun``: ``R = A mu (1-eps)^2 <1/d^2> / eps^3 + B rho (1-eps) |U_s| <1/d> / eps^3``
        (Ergun 1952, Chem. Eng. Prog. 48:89); ``di_felice``: ``R = n f_D / (eps |U_s|)`` with
        ``n = (1-eps) / (pi d^3/6)`` and the Di Felice drag ``f_D`` of
        :func:`rom.physics.correlations.di_felice_drag` at ``d = 1 / <1/d>``.
    eps : ndarray
        Porosity [-].
    slip_m_s : ndarray
        Superficial slip speed ``|U_s|`` [m/s].
    gas : GasState
    inv_d : ndarray
        ``<1/d>`` [1/m] of the effective diameters (sphericity times diameter).
    inv_d2 : ndarray, optional
        ``<1/d^2>`` [1/m^2] (Ergun; default ``inv_d**2``).
    """
    _check_drag(drag)
    e = np.asarray(eps, dtype=float)
    s = np.maximum(np.abs(np.asarray(slip_m_s, dtype=float)), MIN_SLIP_M_S)
    mu, rho = gas.viscosity_Pa_s, gas.density_kg_m3
    if drag == "ergun":
        i2 = inv_d * inv_d if inv_d2 is None else inv_d2
        return (
            ERGUN_VISCOUS * mu * (1.0 - e) ** 2 * i2 + ERGUN_INERTIAL * rho * (1.0 - e) * s * inv_d
        ) / e**3
    d = 1.0 / np.asarray(inv_d, dtype=float)
    f = di_felice_drag(s, d, e, rho, mu)
    n = (1.0 - e) / (math.pi * d**3 / 6.0)
    return n * f / (e * s)


@dataclass(frozen=True)
class CouplingSettings:
    """Numerical settings of the coupling.

    Parameters
    ----------
    drag : {"ergun", "di_felice"}
        Drag model.
    kernel_width_d : float
        Kernel width in mean particle diameters (twice the Gaussian's standard deviation).
    interval_steps : int
        DEM steps between coupling updates.
    max_porosity : float
        Porosity cap of the resistance laws (empty cells) [-].
    tolerance : float
        Picard iteration stops when the largest relative change of the cells' slip speed
        falls below this [-].
    max_iterations : int
        Picard iteration limit.
    relaxation : float
        Under-relaxation of the slip speed between Picard iterations (0.5 makes the Ergun
        fixed point a contraction with factor below 1/2 at any Reynolds number).
    """

    drag: str = "ergun"
    kernel_width_d: float = 2.0
    interval_steps: int = 50
    max_porosity: float = 0.99
    tolerance: float = 1e-10
    max_iterations: int = 200
    relaxation: float = 0.5

    def __post_init__(self) -> None:
        _check_drag(self.drag)
        if not 0.5 <= self.kernel_width_d <= 10.0:
            raise CouplingError(
                f"kernel_width_d must lie in [0.5, 10] diameters, got {self.kernel_width_d}"
            )
        if self.interval_steps < 1:
            raise CouplingError(f"interval_steps must be >= 1, got {self.interval_steps}")
        if not 0.5 < self.max_porosity < 1.0:
            raise CouplingError(f"max_porosity must lie in (0.5, 1), got {self.max_porosity}")
        if not 0.0 < self.relaxation <= 1.0:
            raise CouplingError(f"relaxation must lie in (0, 1], got {self.relaxation}")
        if not self.tolerance > 0.0 or self.max_iterations < 1:
            raise CouplingError("tolerance must be > 0 and max_iterations >= 1")


@dataclass(frozen=True, eq=False)
class GasSolution:
    """A converged gas flow on a coupling grid.

    Attributes
    ----------
    pressure_Pa : ndarray, shape (n_lat, n_z)
        Gauge pressure at the cell centres [Pa] (0 at the top outlet; NaN in closed cells).
    velocity_m_s : ndarray, shape (n_lat, n_z, 2)
        Superficial gas velocity (lateral, z) at the cell centres [m/s].
    slip_m_s : ndarray, shape (n_lat, n_z)
        Superficial slip speed the cells' resistance was evaluated at [m/s].
    resistance_Pa_s_m2 : ndarray, shape (n_lat, n_z)
        Converged resistance R [Pa s/m^2].
    porosity : ndarray, shape (n_lat, n_z)
        Porosity used (capped) [-].
    inflow_m3_s, outflow_m3_s : float
        Imposed inflow and the flow leaving through the top [m^3/s] (equal: mass conservation).
    inlet_force_N : ndarray, shape (2,)
        Pressure force on the gas at the inflow faces, (lateral, z) [N]; for a bottom inflow
        the z part is the pressure drop times the area (the outlet is at p = 0).
    iterations : int
        Picard iterations.
    """

    pressure_Pa: np.ndarray
    velocity_m_s: np.ndarray
    slip_m_s: np.ndarray
    resistance_Pa_s_m2: np.ndarray
    porosity: np.ndarray
    inflow_m3_s: float
    outflow_m3_s: float
    inlet_force_N: np.ndarray
    iterations: int

    def mean_pressure_Pa(self, grid: CouplingGrid) -> np.ndarray:
        """Pressure averaged over each horizontal row, fluid-volume weighted [Pa], (n_z,)."""
        vf = grid.fluid_volume_m3()
        p = np.where(np.isfinite(self.pressure_Pa), self.pressure_Pa, 0.0)
        return np.sum(p * vf, axis=0) / np.maximum(np.sum(vf, axis=0), 1e-300)


@dataclass(frozen=True, eq=False)
class _Faces:
    """Internal and boundary faces of the active cells (flat cell indices)."""

    a: np.ndarray  # cell on the low side
    b: np.ndarray  # cell on the high side
    area: np.ndarray
    dist: np.ndarray
    axis: np.ndarray  # 0 lateral, 1 z
    top: np.ndarray  # cells with an outlet face
    top_area: np.ndarray
    top_dist: np.ndarray


def _faces(grid: CouplingGrid) -> _Faces:
    n_lat, n_z = grid.shape
    le, ze = grid.lateral_edges_m, grid.z_edges_m
    f = grid.open_fraction
    dz = np.diff(ze)
    lc, zc = grid.lateral_centres_m, grid.z_centres_m
    idx = np.arange(n_lat * n_z).reshape(n_lat, n_z)
    # lateral faces between column i and i+1, at edge i+1
    if grid.kind == "axisymmetric":
        lat_area = 2.0 * math.pi * le[1:-1, None] * dz[None, :]
    else:
        lat_area = np.broadcast_to(grid.depth_m * dz[None, :], (n_lat - 1, n_z))
    lat_area = lat_area * np.minimum(f[:-1], f[1:])
    lat_dist = np.broadcast_to(np.diff(lc)[:, None], (n_lat - 1, n_z))
    ver_area = grid.cross_section_m2()[:, None] * np.minimum(f[:, :-1], f[:, 1:])
    ver_dist = np.broadcast_to(np.diff(zc)[None, :], (n_lat, n_z - 1))
    a = np.concatenate([idx[:-1].ravel(), idx[:, :-1].ravel()])
    b = np.concatenate([idx[1:].ravel(), idx[:, 1:].ravel()])
    area = np.concatenate([lat_area.ravel(), ver_area.ravel()])
    dist = np.concatenate([lat_dist.ravel(), ver_dist.ravel()])
    axis = np.concatenate([np.zeros(lat_area.size, int), np.ones(ver_area.size, int)])
    keep = area > 0.0
    top_area = grid.cross_section_m2() * f[:, -1]
    top_keep = top_area > 0.0
    return _Faces(
        a[keep],
        b[keep],
        area[keep],
        dist[keep],
        axis[keep],
        idx[:, -1][top_keep],
        top_area[top_keep],
        np.full(int(top_keep.sum()), 0.5 * dz[-1]),
    )


def _inflow_faces(grid: CouplingGrid, inflows: Sequence[GasInflow]) -> tuple[np.ndarray, ...]:
    """Inflow faces: cells, flows [m^3/s], areas [m^2], half cell widths [m], axis (0 lateral,
    1 z) and the sign of the entering direction along that axis."""
    n_lat, n_z = grid.shape
    le, ze = grid.lateral_edges_m, grid.z_edges_m
    f = grid.open_fraction
    idx = np.arange(n_lat * n_z).reshape(n_lat, n_z)
    parts: list[tuple[np.ndarray, ...]] = []
    for q in inflows:
        if q.side == "bottom":
            c = idx[:, 0]
            lo, hi = le[:-1], le[1:]
            a0, a1 = q.range_m if q.range_m is not None else (le[0], le[-1])
            if grid.kind == "axisymmetric":
                ov = math.pi * (np.clip(hi, a0, a1) ** 2 - np.clip(lo, a0, a1) ** 2)
            else:
                ov = (np.clip(hi, a0, a1) - np.clip(lo, a0, a1)) * grid.depth_m
            area = ov * f[:, 0]
            half = np.full(n_lat, 0.5 * (ze[1] - ze[0]))
            axis, sign = 1, 1.0
        else:
            if q.side == "left" and grid.kind == "axisymmetric":
                raise CouplingError("an axisymmetric grid's left side is the axis: no inflow")
            col = 0 if q.side == "left" else n_lat - 1
            edge = le[0] if q.side == "left" else le[-1]
            c = idx[col]
            a0, a1 = q.range_m if q.range_m is not None else (ze[0], ze[-1])
            seg = np.clip(ze[1:], a0, a1) - np.clip(ze[:-1], a0, a1)
            width = 2.0 * math.pi * edge if grid.kind == "axisymmetric" else grid.depth_m
            area = seg * width * f[col]
            half = np.full(n_z, 0.5 * (le[col + 1] - le[col]))
            axis, sign = 0, (1.0 if q.side == "left" else -1.0)
        total = float(area.sum())
        if q.flow_m3_s > 0.0 and total <= 0.0:
            raise CouplingError(f"inflow on side {q.side} range {q.range_m} has no open face")
        keep = area > 0.0
        k = int(keep.sum())
        parts.append(
            (
                c[keep],
                q.flow_m3_s * area[keep] / max(total, 1e-300),
                area[keep],
                half[keep],
                np.full(k, axis),
                np.full(k, sign),
            )
        )
    if not parts:
        e = np.zeros(0)
        return e.astype(int), e, e, e, e.astype(int), e
    return tuple(np.concatenate(col) for col in zip(*parts, strict=True))


def solve_gas(
    grid: CouplingGrid,
    field_: PorosityField,
    gas: GasState,
    inflows: Sequence[GasInflow],
    settings: CouplingSettings | None = None,
    *,
    solid_velocity_m_s: np.ndarray | None = None,
    shape_factor: float = 1.0,
    reference_diameter_m: float | None = None,
) -> GasSolution:
    """Steady Darcy-Forchheimer gas flow through the porosity field.

    ``-grad p = R (U - eps V_s)`` in every open cell, mass conservation ``div U = 0``, the
    inflows as fluxes, p = 0 on the top of the grid, no flux through walls and the other sides.
    Finite volumes: face resistance the mean of its two cells' (resistances in series), Picard
    iteration on the cells' slip speeds with under-relaxation, a sparse direct solve each.

    Parameters
    ----------
    grid : CouplingGrid
    field_ : PorosityField
        From :func:`porosity_field` on the same grid.
    gas : GasState
    inflows : sequence of GasInflow
    settings : CouplingSettings, optional
    solid_velocity_m_s : ndarray, shape (n_lat, n_z, 2), optional
        Volume-averaged solid velocity (lateral, z) per cell [m/s] (default: fixed bed).
    shape_factor : float
        Sphericity: the effective diameter is ``shape_factor * 2 r``.
    reference_diameter_m : float, optional
        Effective diameter [m] used in cells without particles (default: the mean of the
        field's Sauter diameters).

    Raises
    ------
    CouplingError
        If the Picard iteration does not converge or no outlet is open.
    """
    cfg = settings or CouplingSettings()
    n_lat, n_z = grid.shape
    nc = n_lat * n_z
    open_ = (grid.open_fraction >= MIN_OPEN_FRACTION).ravel()
    eps = np.minimum(field_.porosity, cfg.max_porosity).ravel()
    has = field_.solid_volume_m3.ravel() > 0.0
    if reference_diameter_m is None:
        if not np.any(has):
            raise CouplingError("no particles on the grid: give reference_diameter_m")
        reference_diameter_m = 1.0 / float(np.mean(field_.inverse_diameter_m.ravel()[has]))
    inv_d_ref = 1.0 / (shape_factor * reference_diameter_m)
    inv_d = np.where(has, field_.inverse_diameter_m.ravel() / shape_factor, inv_d_ref)
    inv_d2 = np.where(has, field_.inverse_diameter2_m2.ravel() / shape_factor**2, inv_d_ref**2)
    vs = (
        np.zeros((nc, 2)) if solid_velocity_m_s is None else np.reshape(solid_velocity_m_s, (nc, 2))
    )
    faces = _faces(grid)
    if faces.top.size == 0:
        raise CouplingError("the top row of the grid has no open cell: no gas outlet")
    in_cell, in_flow, in_area, in_half, in_ax, in_sign = _inflow_faces(grid, inflows)
    total_in = float(in_flow.sum())

    act = np.nonzero(open_)[0]
    pos = np.full(nc, -1)
    pos[act] = np.arange(act.size)
    a, b = pos[faces.a], pos[faces.b]
    ax = faces.axis
    # superficial solid-carried flux eps V_s . n across each face (mean of the two cells)
    carried = 0.5 * (eps[faces.a] * vs[faces.a, ax] + eps[faces.b] * vs[faces.b, ax])
    carried_top = eps[faces.top] * vs[faces.top, 1]
    rhs = np.zeros(act.size)
    np.add.at(rhs, pos[in_cell], in_flow)
    np.add.at(rhs, a, -faces.area * carried)
    np.add.at(rhs, b, faces.area * carried)
    np.add.at(rhs, pos[faces.top], -faces.top_area * carried_top)

    u_guess = total_in / float(np.sum(faces.top_area)) if total_in > 0.0 else 0.0
    slip = np.full(nc, abs(u_guess))
    p = np.zeros(act.size)
    u_c = np.zeros((nc, 2))
    iterations = 0
    for _ in range(cfg.max_iterations):
        iterations += 1
        r_c = resistance(cfg.drag, eps, slip, gas, inv_d=inv_d, inv_d2=inv_d2)
        r_f = 0.5 * (r_c[faces.a] + r_c[faces.b])
        cond = faces.area / (r_f * faces.dist)
        cond_top = faces.top_area / (r_c[faces.top] * faces.top_dist)
        rows = np.concatenate([a, b, a, b, pos[faces.top]])
        cols = np.concatenate([a, b, b, a, pos[faces.top]])
        vals = np.concatenate([cond, cond, -cond, -cond, cond_top])
        mat = sp.csc_matrix((vals, (rows, cols)), shape=(act.size, act.size))
        p = spla.spsolve(mat, rhs)
        # face velocities, then cell-centre velocities (mean of the two faces per direction)
        flux = cond * (p[a] - p[b]) + faces.area * carried
        u_f = flux / faces.area
        acc = np.zeros((nc, 2))
        np.add.at(acc, (faces.a, ax), u_f)
        np.add.at(acc, (faces.b, ax), u_f)
        u_top = cond_top * p[pos[faces.top]] / faces.top_area + carried_top
        acc[faces.top, 1] += u_top
        in_u = in_flow / in_area
        np.add.at(acc, (in_cell, in_ax), in_sign * in_u)
        # a wall face (no flux) counts as a zero velocity on that side
        u_c = acc / 2.0
        new_slip = np.hypot(u_c[:, 0] - eps * vs[:, 0], u_c[:, 1] - eps * vs[:, 1])
        change = np.max(np.abs(new_slip - slip) / np.maximum(new_slip, MIN_SLIP_M_S + abs(u_guess)))
        converged = change < cfg.tolerance
        slip = np.where(open_, slip + cfg.relaxation * (new_slip - slip), 0.0)
        if converged:
            break
    else:
        raise CouplingError(
            f"gas Picard iteration did not converge to {cfg.tolerance:g} in "
            f"{cfg.max_iterations} iterations (last change {change:.3g})"
        )
    r_c = resistance(cfg.drag, eps, slip, gas, inv_d=inv_d, inv_d2=inv_d2)
    pressure = np.full(nc, np.nan)
    pressure[act] = p
    outflow = float(np.sum(cond_top * p[pos[faces.top]] + faces.top_area * carried_top))
    # pressure on the inflow faces: extrapolated over the half cell with the cell's law
    s_in = in_u * in_sign - eps[in_cell] * vs[in_cell, in_ax]
    p_in = pressure[in_cell] + in_sign * r_c[in_cell] * s_in * in_half
    force = np.zeros(2)
    np.add.at(force, in_ax, in_sign * p_in * in_area)
    if grid.kind == "axisymmetric":
        force[0] = 0.0  # the ring's radial pressure forces cancel around the axis
    return GasSolution(
        pressure_Pa=pressure.reshape(n_lat, n_z),
        velocity_m_s=u_c.reshape(n_lat, n_z, 2),
        slip_m_s=slip.reshape(n_lat, n_z),
        resistance_Pa_s_m2=r_c.reshape(n_lat, n_z),
        porosity=eps.reshape(n_lat, n_z),
        inflow_m3_s=total_in,
        outflow_m3_s=outflow,
        inlet_force_N=force,
        iterations=iterations,
    )

"""Steady gas flow through the packed bed: Darcy-Forchheimer with Ergun's coefficients.

The superficial gas velocity ``u`` and the pressure gradient obey Ergun's law (Ergun 1952,
Chem. Eng. Prog. 48:89) pointwise,

    |grad p| = a |u| + b |u|^2,   a = 150 mu (1 - eps)^2 / (d^2 eps^3),
                                   b = 1.75 rho (1 - eps) / (d eps^3),

so that ``u = -K(|grad p|) grad p`` with ``K(g) = 2 / (a + sqrt(a^2 + 4 b g))`` (the positive
root, finite at g = 0), and mass conservation gives ``div(K grad p) = 0``. It is solved with
P2 elements by Newton's method (exact Jacobian), in plane 2D or axisymmetric (x = r)
coordinates. ``d`` is the effective particle diameter (Sauter diameter times sphericity for
non-spherical particles).

Near-wall porosity (optional): ``eps(y) = eps_b (1 + C exp(-N y / d))`` with ``y`` the distance
to the nearest wall, the exponential (non-oscillating) wall-voidage form introduced by Vortmeyer
& Schuster (1983, Chem. Eng. Sci. 38:1691) for flow-profile
calculations, with the constants C = 1.36, N = 5.0 that Giese, Rottschaefer & Vortmeyer (1998,
AIChE J. 44:484, doi:10.1002/aic.690440225) fitted for beds of spheres (bulk porosity about
0.4, y and d as here). Check of the constants: at a plane wall a packing of spheres has local
porosity 1 (point contacts), and ``eps_b (1 + C)`` is 0.99 for eps_b = 0.42
(1.00 needs C = (1 - eps_b) / eps_b = 1.38); for looser beds (eps_b > 1 / 2.36 = 0.424)
``eps_b (1 + C)`` exceeds 1, so the porosity is capped below 1. The exponential form smooths out
the damped oscillation of the measured radial porosity (about 1.5 d wavelength); oscillatory
fits such as de Klerk's (2003, AIChE J. 49:2022, doi:10.1002/aic.690490812) are not
implemented: the gas solver's element size (several d) could not resolve them anyway, and the
channelling integral over the first few d is what the pressure drop feels.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse.linalg as spla
from skfem import (
    Basis,
    BilinearForm,
    ElementTriP2,
    FacetBasis,
    Functional,
    LinearForm,
    MeshTri,
    condense,
)
from skfem.helpers import dot, grad

from fem_core.domain import GAS_INLET, TOP, WALL, Domain2D
from fem_core.errors import ConvergenceError
from fem_core.mesh import MeshOptions, build_mesh

#: Ergun's viscous and inertial constants (Ergun 1952).
ERGUN_VISCOUS = 150.0
ERGUN_INERTIAL = 1.75
#: Porosity cap of the wall model: the near-wall voidage must stay below 1.
_MAX_POROSITY = 0.99


@dataclass(frozen=True)
class GasProperties:
    """Gas density (kg/m^3) and dynamic viscosity (Pa s)."""

    density_kg_m3: float
    viscosity_Pa_s: float

    def __post_init__(self) -> None:
        if not self.density_kg_m3 > 0.0 or not self.viscosity_Pa_s > 0.0:
            raise ValueError("gas density and viscosity must be positive")


@dataclass(frozen=True)
class WallPorosity:
    """Exponential near-wall porosity increase ``eps_b (1 + C exp(-N y / d))``.

    Parameters
    ----------
    amplitude : float
        C (-), >= 0; Giese et al. (1998): 1.36 (see the module docstring for the check).
    decay : float
        N (-), > 0; Giese et al. (1998): 5.0, so the excess porosity falls to 1/e within
        0.2 d of the wall.
    wall_tags : tuple of str
        Boundary tags that count as walls for the distance y.
    """

    amplitude: float = 1.36
    decay: float = 5.0
    wall_tags: tuple[str, ...] = (WALL,)

    def __post_init__(self) -> None:
        if not self.amplitude >= 0.0:
            raise ValueError(f"wall-porosity amplitude C must be >= 0, got {self.amplitude}")
        if not self.decay > 0.0:
            raise ValueError(f"wall-porosity decay N must be positive, got {self.decay}")


@dataclass(frozen=True)
class PackedBed:
    """The bed the gas flows through.

    Parameters
    ----------
    particle_diameter_m : float
        Effective diameter d (m), Sauter diameter times sphericity.
    porosity : float
        Bulk porosity eps_b (-), in (0, 1).
    wall_porosity : WallPorosity or None
        Optional near-wall porosity increase.
    """

    particle_diameter_m: float
    porosity: float
    wall_porosity: WallPorosity | None = None

    def __post_init__(self) -> None:
        if not self.particle_diameter_m > 0.0:
            raise ValueError("particle_diameter_m must be positive")
        if not 0.0 < self.porosity < 1.0:
            raise ValueError("porosity must lie in (0, 1)")


def ergun_coefficients(
    porosity: np.ndarray | float, diameter_m: float, gas: GasProperties
) -> tuple[np.ndarray, np.ndarray]:
    """Ergun's ``a`` (Pa s/m^2) and ``b`` (Pa s^2/m^3) so that ``dp/L = a u + b u^2``."""
    eps = np.asarray(porosity, dtype=float)
    a = ERGUN_VISCOUS * gas.viscosity_Pa_s * (1 - eps) ** 2 / (diameter_m**2 * eps**3)
    b = ERGUN_INERTIAL * gas.density_kg_m3 * (1 - eps) / (diameter_m * eps**3)
    return a, b


def ergun_pressure_gradient(
    superficial_velocity_m_s: float, porosity: float, diameter_m: float, gas: GasProperties
) -> float:
    """Closed-form Ergun pressure drop per bed height (Pa/m) at a superficial velocity (m/s)."""
    a, b = ergun_coefficients(porosity, diameter_m, gas)
    u = superficial_velocity_m_s
    return float(a * u + b * u * u)


def ergun_velocity(gradient_Pa_m: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Superficial velocity (m/s) that gives the pressure gradient (Pa/m): inverse of Ergun."""
    g = np.asarray(gradient_Pa_m, dtype=float)
    return 2.0 * g / (a + np.sqrt(a * a + 4.0 * b * g))


@dataclass(frozen=True)
class GasNumerics:
    """Numerical settings of the gas solver.

    Parameters
    ----------
    mesh : MeshOptions
        Element sizes for :func:`solve_gas`.
    tolerance : float
        Newton stops when the relative pressure update falls below this (-).
    max_iterations : int
        Newton iteration limit.
    cache_dir : str or None
        Mesh cache folder.
    """

    mesh: MeshOptions = field(default_factory=MeshOptions)
    tolerance: float = 1e-8  # round-off floor of the update on graded meshes is about 1e-9
    max_iterations: int = 30
    cache_dir: str | None = None


@dataclass(frozen=True)
class GasResult:
    """A converged gas-flow solution.

    Attributes
    ----------
    mesh : skfem.MeshTri
        The mesh.
    basis : skfem.Basis
        P2 pressure basis.
    pressure : ndarray
        P2 pressure coefficients (Pa), gauge against the outlet.
    inflow : float
        Imposed inflow (m^2/s per unit depth in plane 2D; m^3/s for the whole tube in
        axisymmetric coordinates).
    outflow : float
        Sum of the positive outward fluxes through the pressure boundaries, from the discrete
        residual (same unit): equals the inflow to solver precision (mass conservation).
    boundary_outflow : dict of str to float
        Outward flux through each pressure boundary (negative where gas enters).
    iterations : int
        Newton iterations.
    history : tuple of float
        Relative pressure update per iteration (-).
    dofs : int
        Unknowns.
    wall_s : float
        Wall-clock time (s), meshing excluded.
    axisymmetric : bool
        Whether x is the radius.
    """

    mesh: MeshTri
    basis: Basis
    pressure: np.ndarray
    inflow: float
    outflow: float
    boundary_outflow: dict[str, float]
    iterations: int
    history: tuple[float, ...]
    dofs: int
    wall_s: float
    axisymmetric: bool
    bed: PackedBed
    gas: GasProperties

    def cell_velocity(self) -> np.ndarray:
        """Superficial gas velocity ``-K grad p`` averaged over each triangle (m/s), (ne, 2)."""
        g_vec = np.asarray(self.basis.interpolate(self.pressure).grad)  # (2, ne, nq)
        xq = np.asarray(self.basis.global_coordinates())
        eps = porosity_field(self.mesh, self.bed, xq)
        a, b = ergun_coefficients(eps, self.bed.particle_diameter_m, self.gas)
        g = np.sqrt(np.sum(g_vec**2, axis=0))
        u = -(2.0 / (a + np.sqrt(a * a + 4.0 * b * g)))[None] * g_vec
        dx = np.asarray(self.basis.dx)
        return (np.sum(u * dx[None], axis=2) / np.sum(dx, axis=1)[None]).T

    def pressure_drops(self, taps: Mapping[str, tuple[float, float]]) -> dict[str, float]:
        """Pressure drop (Pa) between consecutive taps, keyed ``"lower-upper"``."""
        p = self.taps(taps)
        names = list(taps)
        return {f"{a}-{b}": p[a] - p[b] for a, b in zip(names[:-1], names[1:], strict=True)}

    def pressure_at(self, points: np.ndarray) -> np.ndarray:
        """Pressure (Pa) at points of shape (2, n)."""
        return self.basis.probes(np.asarray(points, dtype=float)) @ self.pressure

    def taps(self, taps: Mapping[str, tuple[float, float]]) -> dict[str, float]:
        """Pressure (Pa) at named tap positions ``name -> (x, z)`` (m)."""
        names = list(taps)
        pts = np.array([taps[n] for n in names], dtype=float).T
        return dict(zip(names, map(float, self.pressure_at(pts)), strict=True))


def porosity_field(mesh: MeshTri, bed: PackedBed, points: np.ndarray) -> np.ndarray:
    """Porosity (-) at points (2, ...) from the bulk value and the optional wall model."""
    eps = np.full(points.shape[1:], bed.porosity)
    wp = bed.wall_porosity
    if wp is None:
        return eps
    facets = np.concatenate([mesh.boundaries[t] for t in wp.wall_tags if t in mesh.boundaries])
    if facets.size == 0:
        return eps
    a = mesh.p[:, mesh.facets[0, facets]]
    b = mesh.p[:, mesh.facets[1, facets]]
    flat = points.reshape(2, -1)
    dist = np.full(flat.shape[1], np.inf)
    for start in range(0, facets.size, 256):  # chunks keep the (points x facets) array small
        sa, sb = a[:, start : start + 256], b[:, start : start + 256]
        ab = sb - sa
        ap = flat[:, :, None] - sa[:, None, :]
        s = np.clip(np.sum(ap * ab[:, None, :], axis=0) / np.sum(ab * ab, axis=0), 0.0, 1.0)
        d = np.sqrt(np.sum((ap - s[None] * ab[:, None, :]) ** 2, axis=0))
        dist = np.minimum(dist, d.min(axis=1))
    y = dist.reshape(points.shape[1:])
    eps = bed.porosity * (1.0 + wp.amplitude * np.exp(-wp.decay * y / bed.particle_diameter_m))
    return np.minimum(eps, _MAX_POROSITY)


def solve_gas_on_mesh(
    mesh: MeshTri,
    bed: PackedBed,
    gas: GasProperties,
    inflow_velocity_m_s: Mapping[str, float],
    pressure_Pa: Mapping[str, float],
    numerics: GasNumerics | None = None,
    axisymmetric: bool = False,
) -> GasResult:
    """Solve ``div(K(|grad p|) grad p) = 0`` on a tagged mesh.

    Parameters
    ----------
    mesh : skfem.MeshTri
        Mesh with named boundaries.
    bed, gas : PackedBed, GasProperties
        Bed and gas.
    inflow_velocity_m_s : mapping of str to float
        Uniform inflow superficial velocity normal to each tagged boundary (m/s, positive in).
    pressure_Pa : mapping of str to float
        Fixed pressure on each tagged boundary (Pa); at least one is required.
    numerics : GasNumerics, optional
        Tolerance and iteration limit.
    axisymmetric : bool
        Treat x as the radius (weights r in all integrals).

    Raises
    ------
    ConvergenceError
        If Newton does not converge.
    """
    num = numerics or GasNumerics()
    if not pressure_Pa:
        raise ValueError("at least one pressure boundary is needed to fix the pressure level")
    t0 = time.perf_counter()
    basis = Basis(mesh, ElementTriP2(), intorder=4)
    xq = np.asarray(basis.global_coordinates())
    eps = porosity_field(mesh, bed, xq)
    a, b = ergun_coefficients(eps, bed.particle_diameter_m, gas)
    weight = xq[0] if axisymmetric else np.ones_like(xq[0])

    load = np.zeros(basis.N)
    inflow = 0.0
    for tag, velocity in inflow_velocity_m_s.items():
        fb = FacetBasis(mesh, ElementTriP2(), facets=mesh.boundaries[tag], intorder=4)

        @LinearForm
        def source(v, w, velocity=velocity):
            return velocity * v * (w.x[0] if axisymmetric else 1.0)

        @Functional
        def area(w):
            return w.x[0] if axisymmetric else 1.0 + 0.0 * w.x[0]

        load += source.assemble(fb)
        inflow += velocity * area.assemble(fb)

    fixed_parts, values = [], []
    for tag, value in pressure_Pa.items():
        d = basis.get_dofs(mesh.boundaries[tag]).all()
        fixed_parts.append(d)
        values.append(np.full(d.size, value))
    fixed = np.concatenate(fixed_parts)
    p = np.zeros(basis.N)
    p[fixed] = np.concatenate(values)

    @BilinearForm
    def jacobian(dp, v, w):
        k, kp, n = w["k"], w["kp"], w["n"]
        return w["r"] * (k * dot(grad(dp), grad(v)) + kp * dot(n, grad(dp)) * dot(n, grad(v)))

    @BilinearForm
    def conductance(dp, v, w):
        return w["r"] * w["k"] * dot(grad(dp), grad(v))

    free = np.setdiff1d(np.arange(basis.N), fixed)
    history: list[float] = []
    for _ in range(num.max_iterations):
        g_vec = basis.interpolate(p).grad
        g = np.sqrt(np.sum(g_vec**2, axis=0))
        s = np.sqrt(a * a + 4.0 * b * g)
        k = 2.0 / (a + s)
        # g dK/dg = -4 b g / (s (a + s)^2): the inertial (Forchheimer) part of the Jacobian.
        kp = -4.0 * b * g / (s * (a + s) ** 2)
        n = g_vec / np.maximum(g, 1e-300)
        kmat = conductance.assemble(basis, k=k, r=weight)
        jmat = jacobian.assemble(basis, k=k, kp=kp, n=n, r=weight)
        res = kmat @ p - load
        jff, rf = condense(jmat, res, D=fixed, expand=False)[:2]
        dp = spla.splu(jff.tocsc()).solve(-rf)
        p[free] += dp
        change = float(np.linalg.norm(dp) / max(np.linalg.norm(p), 1e-300))
        history.append(change)
        if change < num.tolerance:
            break
    else:
        raise ConvergenceError(
            f"gas Newton iteration did not reach {num.tolerance:g} in {num.max_iterations} "
            "iterations",
            history,
        )
    g_vec = basis.interpolate(p).grad
    k = 2.0 / (a + np.sqrt(a * a + 4.0 * b * np.sqrt(np.sum(g_vec**2, axis=0))))
    res = conductance.assemble(basis, k=k, r=weight) @ p - load
    # Axisymmetric integrals above are per radian: the whole tube is 2 pi times that.
    turn = 2.0 * np.pi if axisymmetric else 1.0
    inflow *= turn
    per_tag = {}
    for tag in pressure_Pa:
        d = basis.get_dofs(mesh.boundaries[tag]).all()
        per_tag[tag] = -turn * float(res[d].sum())
    outflow = sum(v for v in per_tag.values() if v > 0.0)
    return GasResult(
        boundary_outflow=per_tag,
        mesh=mesh,
        basis=basis,
        pressure=p,
        inflow=float(inflow),
        outflow=outflow,
        iterations=len(history),
        history=tuple(history),
        dofs=basis.N,
        wall_s=time.perf_counter() - t0,
        axisymmetric=axisymmetric,
        bed=bed,
        gas=gas,
    )


def solve_gas(
    domain: Domain2D,
    bed: PackedBed,
    gas: GasProperties,
    inlet_flux_m2_s: float,
    numerics: GasNumerics | None = None,
    axisymmetric: bool = False,
) -> GasResult:
    """Gas flow in a 2D cross-section: inflow through ``gas_inlet``, outlet ``top`` at p = 0.

    Parameters
    ----------
    domain : Domain2D
        Cross-section with ``gas_inlet`` and ``top`` tags.
    bed, gas : PackedBed, GasProperties
        Bed and gas.
    inlet_flux_m2_s : float
        Total inflow per unit depth (m^2/s), spread uniformly over all ``gas_inlet`` segments;
        with ``axisymmetric`` the total flow of the tube (m^3/s), the domain being the (r, z)
        half-plane with the axis at x = 0.
    axisymmetric : bool
        Treat x as the radius.
    numerics : GasNumerics, optional
        Mesh and Newton settings.
    """
    num = numerics or GasNumerics()
    inlets = domain.segments(GAS_INLET)
    if not inlets or not domain.segments(TOP):
        raise ValueError("solve_gas needs 'gas_inlet' and 'top' boundaries")
    if axisymmetric:
        # Area of each inlet segment swept around the axis: 2 pi int r ds.
        length = sum(
            float(np.pi * (a[0] + b[0]) * np.hypot(b[0] - a[0], b[1] - a[1])) for a, b in inlets
        )
    else:
        length = sum(float(np.hypot(b[0] - a[0], b[1] - a[1])) for a, b in inlets)
    mesh = build_mesh(domain, num.mesh, cache_dir=num.cache_dir)
    return solve_gas_on_mesh(
        mesh,
        bed,
        gas,
        {GAS_INLET: inlet_flux_m2_s / length},
        {TOP: 0.0},
        num,
        axisymmetric=axisymmetric,
    )

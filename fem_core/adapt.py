"""Solution-adaptive meshing of the solid-flow solve: error indicator, size field, remeshing.

A cycle solves on the current mesh, estimates the error of the velocity gradient per element,
and remeshes the whole domain with gmsh, the element sizes following the estimate
(:class:`fem_core.mesh.SizeField`), so that the boundaries stay exact (circles stay circles)
and the boundary tags carry over.

Indicators (:data:`INDICATORS`), per element K:

* ``"velocity_jump"`` (default): ``h_K`` times the RMS shear rate over K, the change of the
  velocity across the element (m/s). In a nearly rigid-plastic material (yield stress far
  above the viscous stress) the plug zones are separated by shear bands (slip lines) that
  the discretisation smears over one or two elements whatever the mesh size, so the band
  carries the velocity jump across one element; the bands move and sharpen under
  refinement and decide the descent profiles. A smooth-error estimator sees such a smeared
  band as a linear velocity ramp and does not mark it.
* ``"zz_gradient"``: the recovered-gradient (Zienkiewicz-Zhu) estimator (Zienkiewicz & Zhu
  1987, Int. J. Numer. Meth. Eng. 24:337, doi:10.1002/nme.1620240206): the discontinuous
  gradient of the P2 velocity is projected in L2 onto continuous P2 functions and
  ``eta_K = || G* - grad u_h ||_{L2(K)}``.
* ``"zz_velocity"``: ``h_K`` times that, an estimate of the local L2 error of the velocity.

Marking: the fixed fraction ``fraction`` of elements with the largest indicator is marked and
their size divided by ``refine`` (the vertex size is the smallest of the adjacent elements'
targets, so the refined zone grows by one ring); the other elements keep their size.

Every solve runs the full continuation in m_p from scratch. ``warm_start`` instead starts
each solve after the first from the previous solution interpolated onto the new mesh, at the
material's m_p: often fewer Picard iterations, but biased towards the previous mesh's
solution: where the fixed-point iteration contracts slowly, the change per iteration falls
below the tolerance far from the fixed point. Off by default; never for a convergence study.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse.linalg as spla
from scipy.spatial import cKDTree
from skfem import Basis, BilinearForm, ElementTriP2, LinearForm, MeshTri

from fem_core.domain import Domain2D
from fem_core.mesh import MeshOptions, SizeField, build_mesh
from fem_core.rheology import shear_rate_from_strain
from fem_core.solid import SolidNumerics, SolidParams, SolidResult, solve_solid

#: Indicators :func:`error_indicator` knows.
INDICATORS = ("velocity_jump", "zz_gradient", "zz_velocity")
#: Area of an equilateral triangle of unit edge: converts sizes (edge lengths) to areas.
_EQUILATERAL_AREA = np.sqrt(3.0) / 4.0


@dataclass(frozen=True)
class AdaptSettings:
    """How a solid-flow solve adapts its mesh.

    Parameters
    ----------
    cycles : int
        Remeshings after the first solve (>= 1); the solve on the last mesh is the result.
    fraction : float
        Fraction of the elements marked for refinement per cycle, in (0, 1]. With the
        one-ring growth of the refined zone, 0.15 about doubles the elements per cycle.
    refine : float
        Size of a marked element over its current size is ``1 / refine`` (-), > 1.
    min_size_m : float
        Smallest element size (m), positive.
    indicator : str
        Error indicator, one of :data:`INDICATORS`.
    warm_start : bool
        Start each solve after the first from the previous solution at the material's m_p
        (no continuation; faster but biased towards the previous solution, see the module
        docstring); not with pressure feedback, which always runs its continuation.
    """

    cycles: int = 3
    fraction: float = 0.15
    refine: float = 2.0
    min_size_m: float = 0.002
    indicator: str = "velocity_jump"
    warm_start: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.cycles, bool) or not isinstance(self.cycles, int) or self.cycles < 1:
            raise ValueError(f"cycles must be an integer >= 1, got {self.cycles!r}")
        if not 0.0 < self.fraction <= 1.0:
            raise ValueError(f"fraction must lie in (0, 1], got {self.fraction}")
        if not self.refine > 1.0:
            raise ValueError(f"refine must be > 1, got {self.refine}")
        if not self.min_size_m > 0.0:
            raise ValueError(f"min_size_m must be positive, got {self.min_size_m}")
        if self.indicator not in INDICATORS:
            raise ValueError(f"indicator must be one of {INDICATORS}, got {self.indicator!r}")


@dataclass(frozen=True)
class AdaptCycle:
    """One solve of an adaptive sequence.

    Attributes
    ----------
    elements, dofs : int
        Triangles of the mesh and unknowns of the solve.
    iterations : int
        Picard iterations.
    estimate : float
        Largest indicator of this solution (unit of the indicator).
    mesh_s, solve_s : float
        Wall-clock seconds of the remeshing (0 for the first mesh) and of the solve.
    """

    elements: int
    dofs: int
    iterations: int
    estimate: float
    mesh_s: float
    solve_s: float


@dataclass(frozen=True)
class AdaptiveSolid:
    """The result of :func:`solve_solid_adaptive`.

    Attributes
    ----------
    result : SolidResult
        The solve on the last (finest) mesh.
    cycles : tuple of AdaptCycle
        Every solve, first mesh first.
    settings : AdaptSettings
        The settings used.
    wall_s : float
        Wall-clock seconds of the whole sequence (meshing included).
    """

    result: SolidResult
    cycles: tuple[AdaptCycle, ...]
    settings: AdaptSettings
    wall_s: float

    def summary(self) -> dict[str, object]:
        """A JSON-ready record of the adaptation (settings and per-cycle figures)."""
        s = self.settings
        return {
            "indicator": s.indicator,
            "cycles": s.cycles,
            "fraction": s.fraction,
            "refine": s.refine,
            "min_size_m": s.min_size_m,
            "warm_start": s.warm_start,
            "elements": [c.elements for c in self.cycles],
            "dofs": [c.dofs for c in self.cycles],
            "iterations": [c.iterations for c in self.cycles],
            "estimate": [c.estimate for c in self.cycles],
            "mesh_s": [c.mesh_s for c in self.cycles],
            "solve_s": [c.solve_s for c in self.cycles],
            "wall_s": self.wall_s,
        }


def element_sizes(mesh: MeshTri) -> np.ndarray:
    """Edge length of the equilateral triangle of each element's area (m), shape (nelems,)."""
    p = mesh.p[:, mesh.t]  # (2, 3, ne)
    area = 0.5 * np.abs(
        (p[0, 1] - p[0, 0]) * (p[1, 2] - p[1, 0]) - (p[0, 2] - p[0, 0]) * (p[1, 1] - p[1, 0])
    )
    return np.sqrt(area / _EQUILATERAL_AREA)


def recovered_gradient_indicator(result: SolidResult) -> np.ndarray:
    """Zienkiewicz-Zhu indicator of the velocity gradient per element (m/s), shape (nelems,).

    ``eta_K = || G* - grad u_h ||_{L2(K)}`` with ``G*`` the L2 projection of the (discontinuous)
    P2 velocity gradient onto continuous P2 functions, component by component.
    """
    ub = result.system.ub
    grad = np.asarray(ub.interpolate(result.velocity).grad)  # (2, 2, ne, nq)
    sb = Basis(result.mesh, ElementTriP2(), quadrature=ub.quadrature)

    @BilinearForm
    def mass(u, v, w):
        return u * v

    @LinearForm
    def load(v, w):
        return w["g"] * v

    lu = spla.splu(mass.assemble(sb).tocsc())
    err2 = np.zeros(grad.shape[2:])
    for i in range(2):
        for j in range(2):
            g = grad[i, j]
            recovered = np.asarray(sb.interpolate(lu.solve(load.assemble(sb, g=g))).value)
            err2 += (recovered - g) ** 2
    return np.sqrt(np.sum(err2 * ub.dx, axis=1))


def velocity_jump_indicator(result: SolidResult) -> np.ndarray:
    """``h_K`` times the RMS shear rate ``sqrt(2 D:D)`` over each element (m/s), (nelems,)."""
    system = result.system
    gd = shear_rate_from_strain(system.velocity_gradient(result.velocity))
    dx = system.ub.dx
    rms = np.sqrt(np.sum(gd**2 * dx, axis=1) / np.sum(dx, axis=1))
    return element_sizes(result.mesh) * rms


def error_indicator(result: SolidResult, name: str) -> np.ndarray:
    """The indicator ``name`` (one of :data:`INDICATORS`) per element, shape (nelems,).

    See the module docstring: ``"velocity_jump"`` (:func:`velocity_jump_indicator`, m/s),
    ``"zz_gradient"`` (:func:`recovered_gradient_indicator`, m/s) and ``"zz_velocity"`` (``h_K``
    times the latter, m^2/s).
    """
    if name == "velocity_jump":
        return velocity_jump_indicator(result)
    if name == "zz_gradient":
        return recovered_gradient_indicator(result)
    if name == "zz_velocity":
        return recovered_gradient_indicator(result) * element_sizes(result.mesh)
    raise ValueError(f"indicator must be one of {INDICATORS}, got {name!r}")


def marked_size_field(mesh: MeshTri, eta: np.ndarray, settings: AdaptSettings) -> SizeField:
    """Sizes that refine the ``settings.fraction`` of elements with the largest ``eta``.

    Parameters
    ----------
    mesh : skfem.MeshTri
        The mesh the indicator was computed on (the background of the field).
    eta : ndarray, shape (nelems,)
        Indicator per element, finite and >= 0.
    settings : AdaptSettings
        Fraction, refinement factor and smallest size.

    Returns
    -------
    SizeField
        On ``mesh``: marked elements ``h_K / refine`` (not below ``min_size_m``), the others
        ``h_K``; each vertex takes the smallest target of its elements.
    """
    eta = np.asarray(eta, dtype=float)
    if eta.shape != (mesh.t.shape[1],) or not np.all(np.isfinite(eta)) or np.any(eta < 0.0):
        raise ValueError("eta must hold one finite, non-negative value per element")
    h = element_sizes(mesh)
    n_mark = int(np.ceil(settings.fraction * eta.size))
    marked = np.argsort(-eta, kind="stable")[:n_mark]
    target = h.copy()
    target[marked] = np.maximum(h[marked] / settings.refine, settings.min_size_m)
    vertex = np.full(mesh.p.shape[1], np.inf)
    np.minimum.at(vertex, mesh.t.ravel(), np.tile(target, 3))
    lo = min(settings.min_size_m, float(target.min()))
    return SizeField(mesh.p, mesh.t, vertex, lo, float(h.max()) * 1.0001)


def transfer_velocity(result: SolidResult, target: SolidResult | MeshTri) -> np.ndarray:
    """Interpolate the P2 velocity of ``result`` onto the P2 nodes of another mesh.

    Parameters
    ----------
    result : SolidResult
        The source solution.
    target : SolidResult or skfem.MeshTri
        The mesh (or a solution on it) to interpolate to.

    Returns
    -------
    ndarray, shape (n_velocity_dofs,)
        P2 coefficients on the target mesh (m/s). Nodes outside the source mesh (a curved
        boundary cut by the source's chords) take the value of the nearest source node.
    """
    from skfem import ElementTriP2, ElementVector

    from fem_core.post import VelocityEvaluator

    mesh = target.mesh if isinstance(target, SolidResult) else target
    ub = Basis(mesh, ElementVector(ElementTriP2()), intorder=1)
    comp = np.empty(ub.N, dtype=np.int64)
    for dofs in (ub.nodal_dofs, ub.facet_dofs):
        comp[dofs[0]] = 0
        comp[dofs[1]] = 1
    locs = ub.doflocs
    values = VelocityEvaluator(result)(locs)
    out = values[comp, np.arange(ub.N)]
    missing = np.isnan(out)
    if missing.any():
        src = result.system.ub
        for c in (0, 1):
            pick = np.flatnonzero(missing & (comp == c))
            if pick.size:
                own = np.concatenate([src.nodal_dofs[c], src.facet_dofs[c]])
                _, nearest = cKDTree(src.doflocs[:, own].T).query(locs[:, pick].T)
                out[pick] = result.velocity[own[nearest]]
    return out


def adaptive_solve(
    domain: Domain2D,
    solve: Callable[[MeshTri, np.ndarray | None], SolidResult],
    mesh_options: MeshOptions,
    adapt: AdaptSettings | None = None,
    *,
    cache_dir: str | None = None,
    warm_start: bool = True,
    on_solve: Callable[[int, SolidResult, AdaptCycle], None] | None = None,
) -> AdaptiveSolid:
    """Solve on a sequence of solution-adapted meshes of ``domain``.

    The first mesh is ``build_mesh(domain, mesh_options)``; each cycle computes the indicator
    of the converged solution, marks and refines (gmsh remeshing of the whole domain with the
    marked sizes, :func:`marked_size_field`) and solves again.

    Parameters
    ----------
    domain : Domain2D
        What to mesh.
    solve : callable
        ``solve(mesh, initial_velocity) -> SolidResult``, a converged viscoplastic solve on the
        mesh; ``initial_velocity`` is None or the previous solution transferred to the mesh.
    mesh_options : MeshOptions
        The first mesh.
    adapt : AdaptSettings, optional
        Adaptation settings (default ``AdaptSettings()``).
    cache_dir : str, optional
        Mesh cache folder.
    warm_start : bool
        Whether ``solve`` may be given a start velocity (``adapt.warm_start`` must allow it too).
    on_solve : callable, optional
        Called as ``on_solve(index, result, cycle)`` after every solve (index 0 is the first
        mesh), e.g. to sample profiles or report progress.

    Returns
    -------
    AdaptiveSolid
    """
    settings = adapt or AdaptSettings()
    warm = settings.warm_start and warm_start
    t0 = time.perf_counter()
    mesh = build_mesh(domain, mesh_options, cache_dir=cache_dir)
    mesh_s = time.perf_counter() - t0
    cycles: list[AdaptCycle] = []
    result: SolidResult | None = None
    initial = None
    for index in range(settings.cycles + 1):
        result = solve(mesh, initial)
        eta = error_indicator(result, settings.indicator)
        cycle = AdaptCycle(
            elements=int(mesh.t.shape[1]),
            dofs=int(result.dofs),
            iterations=int(result.iterations),
            estimate=float(eta.max()),
            mesh_s=mesh_s,
            solve_s=result.wall_s,
        )
        cycles.append(cycle)
        if on_solve is not None:
            on_solve(index, result, cycle)
        if index == settings.cycles:
            break
        tm = time.perf_counter()
        field = marked_size_field(mesh, eta, settings)
        mesh = build_mesh(domain, mesh_options, cache_dir=cache_dir, size_field=field)
        if warm:
            initial = transfer_velocity(result, mesh)
        mesh_s = time.perf_counter() - tm
    assert result is not None
    return AdaptiveSolid(
        result=result,
        cycles=tuple(cycles),
        settings=settings,
        wall_s=time.perf_counter() - t0,
    )


def solve_solid_adaptive(
    domain: Domain2D,
    params: SolidParams,
    numerics: SolidNumerics | None = None,
    adapt: AdaptSettings | None = None,
    on_solve: Callable[[int, SolidResult, AdaptCycle], None] | None = None,
) -> AdaptiveSolid:
    """Solve the descent on a sequence of solution-adapted meshes (:func:`adaptive_solve`).

    The first mesh is ``numerics.mesh`` (as :func:`fem_core.solid.solve_solid`); every solve
    is converged to ``numerics.tolerance``, after the first from the transferred previous
    solution when ``adapt.warm_start`` (not with pressure feedback).

    Parameters
    ----------
    domain, params, numerics
        As for :func:`fem_core.solid.solve_solid`.
    adapt : AdaptSettings, optional
        Adaptation settings (default ``AdaptSettings()``).
    on_solve : callable, optional
        See :func:`adaptive_solve`.

    Returns
    -------
    AdaptiveSolid

    Raises
    ------
    fem_core.ConvergenceError
        If a solve does not converge.
    """
    num = numerics or SolidNumerics()

    def solve(mesh: MeshTri, initial: np.ndarray | None) -> SolidResult:
        return solve_solid(domain, params, num, mesh=mesh, initial_velocity=initial)

    return adaptive_solve(
        domain,
        solve,
        num.mesh,
        adapt,
        cache_dir=num.cache_dir,
        warm_start=not num.pressure_feedback,
        on_solve=on_solve,
    )

"""Steady viscoplastic (Bingham-Papanastasiou) flow of the descending burden.

:func:`solve_viscoplastic` is the engine on any tagged mesh; :func:`solve_solid` wraps it for a
:class:`~fem_core.domain.Domain2D` with the standard tags (walls and internals slip, the outlet
discharges the imposed flux, the top is the free bed surface).

Model (see :mod:`fem_core.rheology`): steady incompressible Stokes flow with the apparent
viscosity ``mu = mu_p + tau_y (1 - exp(-m_p gamma_dot)) / gamma_dot``,
``tau_y = c + max(p, 0) sin(phi)``, body force ``rho_b g``. Boundary conditions:

* walls and internals: Navier slip, weakly imposed (:mod:`fem_core.stokes`);
* outlet: the discharge per unit depth is imposed as a parabolic descent profile that vanishes
  at the outlet corners (a plug profile leaks mass through the corner facets);
* top: the bed surface is traction free (``sigma n = 0``, so ``p`` is about 0 there). This fixes
  the pressure level physically; with a uniform-descent Dirichlet top the pressure would only be
  known up to a constant and gravity could not set the yield stress. The surface descent is an
  output; its mean equals the imposed discharge divided by the width (mass conservation).
* optional depth-averaged friction of front and back plates of a quasi-2D rig,
  ``f = -2 mu_w max(p, 0) u / (W |u|)`` (the usual quasi-2D Hele-Shaw-cell wall-friction term,
  e.g. Jop, Forterre & Pouliquen 2006 Nature 441:727 (doi:10.1038/nature04801) with a Coulomb
  wall), linearised by Picard.

Iteration (the robust path of the prototype, FEM_NOTES pitfalls 1-2): Picard on the viscosity,
relaxed in log-viscosity; continuation in m_p from ``m_start`` to the material's value with the
yield stress from the lithostatic pressure; then the solved pressure is fed back into the yield
stress (relaxed, clipped at zero) until velocity and pressure stop changing.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
from skfem import MeshTri

from fem_core.domain import OUTLET, TOP, Domain2D
from fem_core.errors import ConvergenceError
from fem_core.mesh import MeshOptions, build_mesh
from fem_core.rheology import BinghamPapanastasiou
from fem_core.stokes import BoundaryCondition, SlipWall, StokesSystem, VelocityBC

#: Standard gravity (m/s^2).
G_STANDARD = 9.80665


@dataclass(frozen=True)
class PlateFriction:
    """Depth-averaged Coulomb friction of the front and back plates of a quasi-2D rig.

    Parameters
    ----------
    coefficient : float
        Wall friction coefficient mu_w (-), >= 0.
    gap_m : float
        Distance W between the plates (m), positive.
    """

    coefficient: float
    gap_m: float

    def __post_init__(self) -> None:
        if not self.coefficient >= 0.0 or not self.gap_m > 0.0:
            raise ValueError("plate friction needs coefficient >= 0 and gap_m > 0")


@dataclass(frozen=True)
class SolidParams:
    """Physics of one solid-flow solve (all SI).

    Parameters
    ----------
    rheology : BinghamPapanastasiou
        Bulk rheology.
    bulk_density_kg_m3 : float
        Bulk density rho_b (kg/m^3).
    outlet_flux_m2_s : float
        Discharged volume per unit depth and time (m^2/s), > 0 (the 3D discharge divided by the
        rig depth).
    slip_length_m : float
        Navier slip length beta of walls and internals (m); 0 no slip, ``inf`` free slip.
    gravity_m_s2 : float
        Gravitational acceleration, acting in -z (m/s^2).
    plate_friction : PlateFriction or None
        Optional quasi-2D plate friction.
    """

    rheology: BinghamPapanastasiou
    bulk_density_kg_m3: float
    outlet_flux_m2_s: float
    slip_length_m: float = 0.0
    gravity_m_s2: float = G_STANDARD
    plate_friction: PlateFriction | None = None

    def __post_init__(self) -> None:
        if not self.bulk_density_kg_m3 > 0.0:
            raise ValueError("bulk_density_kg_m3 must be positive")
        if not self.outlet_flux_m2_s > 0.0:
            raise ValueError("outlet_flux_m2_s must be positive")
        if not self.slip_length_m >= 0.0:
            raise ValueError("slip_length_m must be >= 0")


@dataclass(frozen=True)
class SolidNumerics:
    """Numerical settings of the viscoplastic solver.

    Parameters
    ----------
    mesh : MeshOptions
        Element sizes for :func:`solve_solid`.
    tolerance : float
        Final tolerance on the relative change of velocity and yield pressure per iteration (-).
    stage_tolerance : float
        Looser tolerance that ends each continuation stage (-).
    max_iterations : int
        Limit on all Picard iterations together.
    relaxation : float
        Weight of the new viscosity in the log-viscosity update, in (0, 1].
    m_start_s : float
        First m_p of the continuation (s).
    m_factor : float
        Largest growth of m_p per continuation stage (-), > 1; a stage that fails is retried
        with the square root of the factor.
    pressure_feedback : bool
        Feed the solved pressure back into the yield stress after the continuation.
    pressure_relaxation : float
        Weight of the new pressure in the yield-pressure update, in (0, 1].
    friction_velocity_floor : float
        Regularisation of ``|u|`` in the plate friction, as a fraction of the mean surface
        descent (-).
    newton_switch : float
        The first stage runs damped Picard until the change per iteration drops below this (-);
        every later iteration is a Newton step (exact shear-thinning Jacobian of the domain
        term; wall viscosity and yield pressure lagged).
    stage_iterations : int
        Newton steps allowed per continuation stage before the m_p step is shortened.
    newton_fallback : float
        A Newton step changing the velocity by more than this (relative) is rejected and
        Picard resumes (-).
    cache_dir : str or None
        Mesh cache folder (None: the default of :func:`fem_core.mesh.default_cache_dir`).
    """

    mesh: MeshOptions = field(default_factory=MeshOptions)
    tolerance: float = 1e-4
    stage_tolerance: float = 1e-2
    max_iterations: int = 200
    relaxation: float = 0.7
    m_start_s: float = 10.0
    m_factor: float = 2.0
    pressure_feedback: bool = False
    pressure_relaxation: float = 0.5
    friction_velocity_floor: float = 0.05
    newton_switch: float = 0.05
    newton_fallback: float = 0.5
    stage_iterations: int = 8
    cache_dir: str | None = None

    def __post_init__(self) -> None:
        if not 0.0 < self.relaxation <= 1.0 or not 0.0 < self.pressure_relaxation <= 1.0:
            raise ValueError("relaxation factors must lie in (0, 1]")
        if not self.m_factor > 1.0 or not self.m_start_s > 0.0:
            raise ValueError("need m_start_s > 0 and m_factor > 1")
        if not 0.0 < self.tolerance <= self.stage_tolerance:
            raise ValueError("need 0 < tolerance <= stage_tolerance")
        if self.max_iterations < 1:
            raise ValueError("max_iterations must be >= 1")


@dataclass(frozen=True)
class SolidResult:
    """A converged solid-flow solution.

    Attributes
    ----------
    mesh : skfem.MeshTri
        The mesh.
    velocity : ndarray, shape (n_velocity_dofs,)
        P2 velocity coefficients (m/s), interleaved (x, z) per node (scikit-fem's layout).
    pressure : ndarray, shape (n_vertices,)
        P1 mean pressure (Pa).
    system : StokesSystem
        The assembler (bases, boundary facets) the fields belong to.
    iterations : int
        Picard iterations in total.
    history : tuple of float
        Relative change per iteration (-), the convergence record.
    stages : tuple of (float, bool, int)
        ``(m_p, pressure feedback on, iterations)`` per continuation stage.
    dofs : int
        Unknowns of the linear system.
    wall_s : float
        Wall-clock time of the solve (s), meshing excluded.
    seconds_per_iteration : float
        Mean wall-clock time of one Picard iteration (s).
    numerics : SolidNumerics
        Settings used.
    """

    mesh: MeshTri
    velocity: np.ndarray
    pressure: np.ndarray
    system: StokesSystem
    iterations: int
    history: tuple[float, ...]
    stages: tuple[tuple[float, bool, int], ...]
    dofs: int
    wall_s: float
    seconds_per_iteration: float
    numerics: SolidNumerics


def solve_viscoplastic(
    mesh: MeshTri,
    conditions: Mapping[str, BoundaryCondition],
    rheology: BinghamPapanastasiou,
    body_force: Callable[[np.ndarray], np.ndarray],
    initial_pressure: Callable[[np.ndarray], np.ndarray],
    numerics: SolidNumerics | None = None,
    plate_friction: PlateFriction | None = None,
    velocity_scale_m_s: float = 1.0,
    pin_pressure: bool = False,
) -> SolidResult:
    """Solve steady Bingham-Papanastasiou flow by continued, damped Picard iteration.

    Parameters
    ----------
    mesh : skfem.MeshTri
        Mesh with named boundaries.
    conditions : mapping of str to BoundaryCondition
        Per boundary tag; unlisted boundaries are traction free.
    rheology : BinghamPapanastasiou
        Material law.
    body_force : callable
        ``f(x) -> (2, ...)`` (N/m^3).
    initial_pressure : callable
        ``p0(x) -> (...)`` pressure estimate (Pa) used for the yield stress before the feedback
        (e.g. lithostatic).
    numerics : SolidNumerics, optional
        Iteration settings.
    plate_friction : PlateFriction, optional
        Quasi-2D plate friction.
    velocity_scale_m_s : float
        Typical velocity (m/s), scales the plate-friction regularisation.
    pin_pressure : bool
        Constrain the mean pressure to zero (when no boundary is traction free).

    Raises
    ------
    ConvergenceError
        If ``max_iterations`` pass before the tolerance is met; carries the history.
    """
    num = numerics or SolidNumerics()
    t0 = time.perf_counter()
    system = StokesSystem(mesh, conditions, body_force, pin_pressure=pin_pressure)
    rhs = system.full_rhs()
    xq = np.asarray(system.ub.global_coordinates())  # (2, ne, nq)
    xf = {tag: np.asarray(fb.global_coordinates()) for tag, (_, fb, _, _) in system.slip.items()}
    p_yield = np.maximum(initial_pressure(xq), 0.0)
    p_yield_f = {tag: np.maximum(initial_pressure(x), 0.0) for tag, x in xf.items()}

    m_final = rheology.papanastasiou_m_s
    feedback_on = num.pressure_feedback and rheology.friction_angle_rad > 0.0
    floor = num.friction_velocity_floor * velocity_scale_m_s
    history: list[float] = []
    stage_log: list[tuple[float, bool, int]] = []
    t_iter = [0.0]

    def budget_left(m_p: float, feedback: bool) -> None:
        if len(history) >= num.max_iterations:
            raise ConvergenceError(
                f"viscoplastic iteration did not reach {num.tolerance:g} in "
                f"{num.max_iterations} iterations (m_p={m_p:g} s, pressure feedback={feedback}; "
                f"last change {history[-1]:.3g})",
                history,
            )

    def friction_of(x: np.ndarray, p_y: np.ndarray) -> np.ndarray | None:
        if plate_friction is None or plate_friction.coefficient == 0.0:
            return None
        speed = np.sqrt(np.sum(np.asarray(system.ub.interpolate(x[: system.nu])) ** 2, axis=0))
        return (
            2.0
            * plate_friction.coefficient
            * p_y
            / (plate_friction.gap_m * np.maximum(speed, floor))
        )

    def viscosities(u, p_y, p_yf, m_p):
        strain = system.velocity_gradient(u)
        gd = _shear_rate_from_strain(strain)
        mu = rheology.apparent_viscosity(gd, p_y, m_p)
        mu_f = {
            t: rheology.apparent_viscosity(system.facet_shear_rate(t, u), p_yf[t], m_p)
            for t in system.slip
        }
        return strain, gd, mu, mu_f

    # Largest yield pressure: scales the Nitsche penalty and the feedback change.
    p_scale = max(float(np.abs(p_yield).max()), rheology.cohesion_Pa, 1e-300)

    def picard(x, m_p, tol, first):
        """Damped Picard in log-viscosity; returns (x, iterations)."""
        if first:
            zero = np.zeros_like(p_yield)
            log_mu = np.log(rheology.apparent_viscosity(zero, p_yield, m_p))
            log_mu_f = {
                t: np.log(rheology.apparent_viscosity(np.zeros_like(p), p, m_p))
                for t, p in p_yield_f.items()
            }
        else:
            _, _, mu, mu_f = viscosities(x[: system.nu], p_yield, p_yield_f, m_p)
            log_mu, log_mu_f = np.log(mu), {t: np.log(v) for t, v in mu_f.items()}
        its = 0
        while True:
            budget_left(m_p, False)
            ti = time.perf_counter()
            matrix = system.assemble(
                np.exp(log_mu),
                {t: np.exp(v) for t, v in log_mu_f.items()},
                friction_of(x, p_yield),
                penalty_viscosity=rheology.max_viscosity(p_scale, m_p),
            )
            x_new = system.solve(matrix, rhs)
            change = 1.0 if first and its == 0 else _rel_change(x_new[: system.nu], x[: system.nu])
            x = x_new
            _, _, mu, mu_f = viscosities(x[: system.nu], p_yield, p_yield_f, m_p)
            w = num.relaxation
            log_mu = (1.0 - w) * log_mu + w * np.log(mu)
            log_mu_f = {t: (1.0 - w) * log_mu_f[t] + w * np.log(mu_f[t]) for t in log_mu_f}
            t_iter[0] += time.perf_counter() - ti
            history.append(change)
            its += 1
            if its >= 2 and change < tol:
                return x, its

    # Stage 0: damped Picard at m_start from the zero-shear-rate viscosity, then Newton.
    m_cur = min(num.m_start_s, m_final)
    x, its = picard(np.zeros(system.ndofs), m_cur, num.newton_switch, first=True)

    def newton(x, m_p, p_y, p_yf, tol, max_its, feedback):
        """Newton iterations; returns (x, p_y, p_yf, converged, iterations)."""
        for k in range(max_its):
            budget_left(m_p, feedback)
            ti = time.perf_counter()
            u = x[: system.nu]
            strain, gd, mu, mu_f = viscosities(u, p_y, p_yf, m_p)
            mu_pen = rheology.max_viscosity(p_scale, m_p)
            picard = system.assemble(mu, mu_f, friction_of(x, p_y), penalty_viscosity=mu_pen)
            jac = picard + system.newton_term(rheology.tangent(gd, p_y, m_p), strain)
            for t in system.slip:
                tan_f = rheology.tangent(system.facet_shear_rate(t, u), p_yf[t], m_p)
                jac = jac + system.facet_newton_term(t, u, tan_f)
            x_new, _ = system.newton_step(picard, jac, x, rhs)
            change = _rel_change(x_new[: system.nu], u)
            if not np.isfinite(change) or change > num.newton_fallback:
                history.append(float(change) if np.isfinite(change) else float("inf"))
                t_iter[0] += time.perf_counter() - ti
                return x, p_y, p_yf, False, k + 1
            x = x_new
            if feedback:
                p = x[system.nu : system.nu + system.np_]
                p_new = np.maximum(np.asarray(system.pb.interpolate(p)), 0.0)
                change = max(change, float(np.abs(p_new - p_y).max()) / p_scale)
                p_y = p_y + num.pressure_relaxation * (p_new - p_y)
                p_yf = {
                    t: p_yf[t]
                    + num.pressure_relaxation
                    * (np.maximum(np.asarray(fp.interpolate(p)), 0.0) - p_yf[t])
                    for t, (_, _, fp, _) in system.slip.items()
                }
            t_iter[0] += time.perf_counter() - ti
            history.append(float(change))
            if change < tol:
                return x, p_y, p_yf, True, k + 1
        return x, p_y, p_yf, False, max_its

    first_tol = num.tolerance if (m_cur == m_final and not feedback_on) else num.stage_tolerance
    x_try, _, _, ok, k = newton(
        x, m_cur, p_yield, p_yield_f, first_tol, num.stage_iterations, False
    )
    if ok:
        x = x_try
    else:
        # Newton is not yet in its basin: keep the damped Picard going to the stage tolerance.
        x, k_p = picard(x, m_cur, first_tol, first=False)
        k += k_p
    stage_log.append((m_cur, False, its + k))

    # Adaptive continuation in m_p: a failed stage is retried with a smaller step.
    factor = num.m_factor
    while m_cur < m_final:
        m_next = min(m_cur * factor, m_final)
        final = m_next == m_final and not feedback_on
        x_try, _, _, ok, k = newton(
            x,
            m_next,
            p_yield,
            p_yield_f,
            num.tolerance if final else num.stage_tolerance,
            num.stage_iterations,
            False,
        )
        if ok:
            x, m_cur = x_try, m_next
            stage_log.append((m_cur, False, k))
            factor = min(factor * 1.5, num.m_factor)
        else:
            factor = np.sqrt(factor)
            if factor < _MIN_M_FACTOR:
                # Newton keeps failing: take the step with damped Picard, which is slow but
                # robust, then let Newton finish it.
                x, k_p = picard(x, m_next, num.newton_switch, first=False)
                x, _, _, ok, k = newton(
                    x,
                    m_next,
                    p_yield,
                    p_yield_f,
                    num.tolerance if final else num.stage_tolerance,
                    num.stage_iterations,
                    False,
                )
                if not ok:
                    raise ConvergenceError(
                        f"m_p continuation stalled at {m_cur:g} s (target {m_final:g} s)", history
                    )
                m_cur = m_next
                stage_log.append((m_cur, False, k_p + k))
                factor = num.m_factor

    if feedback_on:
        x, p_yield, p_yield_f, ok, k = newton(
            x, m_final, p_yield, p_yield_f, num.tolerance, num.max_iterations, True
        )
        if not ok:
            raise ConvergenceError(
                f"pressure-feedback iteration did not reach {num.tolerance:g}", history
            )
        stage_log.append((m_final, True, k))

    wall = time.perf_counter() - t0
    return SolidResult(
        mesh=mesh,
        velocity=x[: system.nu].copy(),
        pressure=x[system.nu : system.nu + system.np_].copy(),
        system=system,
        iterations=len(history),
        history=tuple(history),
        stages=tuple(stage_log),
        dofs=system.ndofs,
        wall_s=wall,
        seconds_per_iteration=t_iter[0] / max(len(history), 1),
        numerics=num,
    )


#: Smallest continuation factor before the m_p continuation gives up (-).
_MIN_M_FACTOR = 1.05


def _rel_change(new: np.ndarray, old: np.ndarray) -> float:
    return float(np.linalg.norm(new - old) / max(np.linalg.norm(new), 1e-300))


def _shear_rate_from_strain(e: np.ndarray) -> np.ndarray:
    """``sqrt(2 D:D)`` from strain components (e_xx, e_zz, e_xz)."""
    return np.sqrt(2.0 * (e[0] ** 2 + e[1] ** 2 + 2.0 * e[2] ** 2))


def _interp_u(system: StokesSystem, x: np.ndarray) -> np.ndarray:
    return np.asarray(system.ub.interpolate(x[: system.nu]))


def outlet_profile(x_left_m: float, x_right_m: float, flux_m2_s: float) -> Callable:
    """Parabolic outlet velocity that vanishes at both ends and carries ``flux`` downwards.

    Returns ``u(x) -> (2, n)`` with ``u_z = -1.5 q / b (1 - xi^2)``, ``xi`` from -1 to 1 across
    the opening of width ``b``, and ``u_x = 0``.
    """
    b = x_right_m - x_left_m
    xc = 0.5 * (x_left_m + x_right_m)
    peak = 1.5 * flux_m2_s / b  # mean of (1 - xi^2) over [-1, 1] is 2/3

    def value(x: np.ndarray) -> np.ndarray:
        xi = (x[0] - xc) / (0.5 * b)
        uz = -peak * np.clip(1.0 - xi * xi, 0.0, None)
        return np.array([np.zeros_like(uz), uz])

    return value


def solve_solid(
    domain: Domain2D, params: SolidParams, numerics: SolidNumerics | None = None
) -> SolidResult:
    """Solve the steady descent of the burden in a tagged 2D domain.

    Tags: ``outlet`` (exactly one horizontal segment, the slide opening) discharges
    ``params.outlet_flux_m2_s``; ``top`` is the free bed surface; ``wall``, ``gas_inlet``,
    ``internal`` and any other tag are Navier-slip walls with ``params.slip_length_m``.

    Parameters
    ----------
    domain : Domain2D
        Cross-section.
    params : SolidParams
        Physics.
    numerics : SolidNumerics, optional
        Mesh and iteration settings.

    Returns
    -------
    SolidResult

    Raises
    ------
    ConvergenceError
        If the Picard iteration does not converge.
    ValueError
        If the domain lacks an outlet or a top, or the outlet is not one horizontal segment.
    """
    num = numerics or SolidNumerics()
    outlets = domain.segments(OUTLET)
    if len(outlets) != 1 or not domain.segments(TOP):
        raise ValueError("solve_solid needs exactly one 'outlet' segment and a 'top' boundary")
    (xa, za), (xb, zb) = outlets[0]
    if abs(za - zb) > 1e-12 * max(1.0, abs(xb - xa)):
        raise ValueError("the outlet segment must be horizontal")
    mesh = build_mesh(domain, num.mesh, cache_dir=num.cache_dir)

    conditions: dict[str, BoundaryCondition] = {
        OUTLET: VelocityBC(outlet_profile(min(xa, xb), max(xa, xb), params.outlet_flux_m2_s))
    }
    for tag in mesh.boundaries:
        if tag not in (OUTLET, TOP):
            conditions[tag] = SlipWall(params.slip_length_m)
    z_top = max(z for seg in domain.segments(TOP) for _, z in seg)
    rho_g = params.bulk_density_kg_m3 * params.gravity_m_s2

    def body_force(x):
        return np.array([np.zeros_like(x[1]), -rho_g * np.ones_like(x[1])])

    def lithostatic(x):
        return rho_g * (z_top - x[1])

    x0, x1, _, _ = domain.bounds
    descent = params.outlet_flux_m2_s / (x1 - x0)
    return solve_viscoplastic(
        mesh,
        conditions,
        params.rheology,
        body_force,
        lithostatic,
        num,
        plate_friction=params.plate_friction,
        velocity_scale_m_s=descent,
    )

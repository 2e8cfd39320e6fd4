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
  wall), regularised at small speeds and linearised by Picard (its coefficient is part of
  the accelerated fixed point);
* optional Coulomb walls per tag (``SolidParams.wall_friction``): traction ``mu_w sigma_n``
  against the slip, regularised over the slip length, with ``sigma_n`` the (clipped, filtered)
  solved mean pressure at the wall (a wall stress ratio K = 1, as in the plate friction);
* optional gas drag: ``-grad p_gas`` of a gas solve on the same mesh as a body force.

Iteration: Picard on the viscosity, i.e. the fixed point
``log mu -> log mu_app(u(mu))``, relaxed in log-viscosity and accelerated by Anderson mixing
(Anderson 1965, J. ACM 12:547, doi:10.1145/321296.321305; for Picard iterations of flow problems
see Pollock, Rebholz & Xiao 2019, SIAM J. Numer. Anal. 57:615, doi:10.1137/18M1206151).
Continuation in m_p from ``m_start`` to the material's value with the yield stress from the
lithostatic pressure. With pressure feedback the solved pressure sets the yield stress instead
(clipped at zero and smoothed by a Helmholtz filter, see :class:`SolidNumerics`; its nodal
values are part of the accelerated fixed point): a lithostatic stage at small m_p, then the
feedback continued in m_p by factors of at most 10^0.75 with a deep (20) Anderson history,
until velocity and yield pressure both stop changing. It is the default.
Why the plain feedback fails: under the lithostatic yield stress an imposed outlet flux pulls
the material through a stiff hopper, so the solved pressure is tensile over much of the lower
bed, strongly so at the outlet corners; clipped, the yield stress there vanishes, the material
turns fluid and the outlet must hold it back, and the iteration swings between the two
states, driven by the node-to-node oscillation of the P1 pressure at the singular corners.
Continuation from a small m_p (10-30 s) keeps each stage near its fixed point, the filter
removes the corner oscillation.

An exact Newton linearisation is available in :mod:`fem_core.stokes` (``newton_term``,
``facet_newton_term``, verified against finite differences) but is not used: at large m_p
its basin of attraction is too small (steps diverge from relative velocity changes of 1e-3),
while accelerated Picard converges.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
from skfem import MeshTri

from fem_core.anderson import anderson_update
from fem_core.domain import OUTLET, TOP, Domain2D
from fem_core.drag import same_mesh_basis, vertex_interpolator
from fem_core.errors import ConvergenceError
from fem_core.gas import GasResult
from fem_core.mesh import MeshOptions, build_mesh
from fem_core.rheology import BinghamPapanastasiou, shear_rate_from_strain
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
    slip_viscosity : {"slip_layer", "bulk"}
        Viscosity of the Navier slip law, see :class:`fem_core.stokes.SlipWall`.
    wall_friction : tuple of (str, float)
        Coulomb wall friction coefficients ``mu_w`` per boundary tag: those tags get the
        regularised Coulomb law of :class:`fem_core.stokes.SlipWall` (``viscosity="coulomb"``)
        with ``slip_length_m`` as the regularisation length; other wall tags keep the Navier
        slip law. Empty (default): Navier slip everywhere.
    """

    rheology: BinghamPapanastasiou
    bulk_density_kg_m3: float
    outlet_flux_m2_s: float
    slip_length_m: float = 0.0
    gravity_m_s2: float = G_STANDARD
    plate_friction: PlateFriction | None = None
    slip_viscosity: str = "slip_layer"
    wall_friction: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        for tag, mu_w in self.wall_friction:
            if not 0.0 <= mu_w < np.inf:
                raise ValueError(f"wall friction of {tag!r} must be finite and >= 0, got {mu_w}")
        if self.wall_friction and not 0.0 < self.slip_length_m < np.inf:
            raise ValueError("Coulomb walls need a finite regularisation length slip_length_m > 0")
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
        A change, not an error: where the accelerated iteration contracts slowly, one small
        change can end it with an error one to two orders of magnitude above the tolerance.
    stage_tolerance : float
        Looser tolerance that ends each continuation stage (-).
    max_iterations : int
        Limit on all Picard iterations together (the solved-pressure feedback typically needs
        70-180, the lithostatic yield stress 40-60).
    relaxation : float
        Weight of the new viscosity in the log-viscosity update (Anderson damping), in (0, 1].
    anderson_depth : int
        Number of previous iterates in the Anderson mixing (0: plain relaxed Picard), without
        pressure feedback.
    m_start_s : float
        First m_p of the continuation (s).
    m_factor : float
        Growth of m_p per continuation stage (-), > 1.
    pressure_feedback : bool
        Yield stress from the solved mean pressure, ``tau_y = c + p_s sin(phi)`` with ``p_s``
        the solved P1 pressure clipped at zero and filtered over ``pressure_filter_m`` (the
        clip acts in the yield stress only: the pressure field itself is returned as solved).
        The default. ``False``: from the ``initial_pressure`` estimate (lithostatic in
        :func:`solve_solid`), about 2.3x cheaper.
    feedback_m_start_s : float
        m_p (s) of the first, lithostatic stage of a feedback solve; the feedback switches on
        there and is continued up to the material's m_p. 10^1.5 s needs fewer iterations than
        10 s and converges as reliably.
    feedback_m_factor : float
        Largest growth of m_p per feedback stage (-), > 1. Factor 10 can stall the joint fixed
        point; 10^0.75 with a deep Anderson history converges in fewer iterations than sqrt(10)
        with a shallow one (from 31.62 s the stages are 100, 316 and 1000 s).
    feedback_anderson_depth : int
        Anderson depth of every stage of a feedback solve, >= 0. The joint (viscosity,
        pressure) fixed point contracts slowly near 1e-3 (a few nodes switch between
        clipped and not); a longer history shortens that plateau.
    feedback_stage_tolerance : float
        ``stage_tolerance`` of the intermediate stages of a feedback solve (-); the stages
        only need to bring the next one near its fixed point.
    pressure_filter_m : float
        Length l (m) of the Helmholtz filter ``(1 - l^2 Laplacian) p_s = max(p, 0)`` applied to
        the fed-back pressure; 0 only clips. Without it (or with too short a length) the
        feedback stalls: the P1 pressure at singular outlet and insert corners swings between
        iterations. The length should stay below the scale of the flow features (0.1 m is
        about 7 diameters of 13 mm particles); on a closed-form Janssen column the default
        biases the pressure by about 1 % (filter slope zero at the boundaries).
    friction_velocity_floor : float
        Regularisation speed ``u_r`` of the plate friction, ``|u| -> sqrt(|u|^2 + u_r^2)``, as
        a fraction of the mean surface descent (-). The smooth form needs about a third fewer
        Picard iterations than ``max(|u|, u_r)`` on the demonstrator (129 against 197 at 0.1 m
        elements) and converges with the gas drag on, where the kinked form stalls.
    reuse_factorisation : bool
        Precondition GMRES with the previous LU factorisation and refactorise only when it
        stalls (see :meth:`fem_core.stokes.StokesSystem.solve`).
    cache_dir : str or None
        Mesh cache folder (None: the default of :func:`fem_core.mesh.default_cache_dir`).
    plateau_tolerance, plateau_window : float or None, int
        With a ``plateau_tolerance`` (default None: off) the last stage also ends when, after
        ``2 plateau_window`` iterations, the median change of the last ``plateau_window``
        iterations is below ``plateau_tolerance`` (-): the iteration then fluctuates at that
        level (Coulomb walls and plates on coarse meshes: medians of 2e-4 to 4e-4 with single
        changes up to 3e-3) instead of contracting further. ``SolidResult.plateau`` records
        the median.
    """

    mesh: MeshOptions = field(default_factory=lambda: MeshOptions(size_m=0.07))
    tolerance: float = 1e-4
    stage_tolerance: float = 1e-2
    max_iterations: int = 300
    relaxation: float = 0.7
    anderson_depth: int = 5
    m_start_s: float = 100.0
    m_factor: float = 10.0
    pressure_feedback: bool = True
    feedback_m_start_s: float = 31.62
    feedback_m_factor: float = 5.6234
    feedback_anderson_depth: int = 20
    feedback_stage_tolerance: float = 3e-2
    pressure_filter_m: float = 0.1
    friction_velocity_floor: float = 0.05
    reuse_factorisation: bool = True
    cache_dir: str | None = None
    plateau_tolerance: float | None = None
    plateau_window: int = 20

    def __post_init__(self) -> None:
        plateau = self.plateau_tolerance
        if (plateau is not None and not plateau >= self.tolerance) or self.plateau_window < 2:
            raise ValueError("need plateau_tolerance >= tolerance and plateau_window >= 2")
        if not 0.0 < self.relaxation <= 1.0:
            raise ValueError("relaxation must lie in (0, 1]")
        if self.anderson_depth < 0 or self.feedback_anderson_depth < 0:
            raise ValueError("anderson_depth and feedback_anderson_depth must be >= 0")
        if not self.m_factor > 1.0 or not self.m_start_s > 0.0:
            raise ValueError("need m_start_s > 0 and m_factor > 1")
        if not self.feedback_m_factor > 1.0 or not self.feedback_m_start_s > 0.0:
            raise ValueError("need feedback_m_start_s > 0 and feedback_m_factor > 1")
        if not self.pressure_filter_m >= 0.0:
            raise ValueError("pressure_filter_m must be >= 0")
        if not 0.0 < self.tolerance <= min(self.stage_tolerance, self.feedback_stage_tolerance):
            raise ValueError("need 0 < tolerance <= stage_tolerance, feedback_stage_tolerance")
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
    plateau : float or None
        Median change over the last window when the last stage ended on a plateau (see
        ``SolidNumerics.plateau_tolerance``); None when it met the tolerance.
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
    plateau: float | None = None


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
    initial_velocity: np.ndarray | None = None,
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
        Quasi-2D plate friction. Its normal stress is the yield pressure: the initial
        (lithostatic) estimate without pressure feedback, the solved pressure with it.
    velocity_scale_m_s : float
        Typical velocity (m/s), scales the plate-friction regularisation.
    pin_pressure : bool
        Constrain the mean pressure to zero (when no boundary is traction free).
    initial_velocity : ndarray, shape (n_velocity_dofs,), optional
        P2 velocity (m/s) on this mesh to start from (e.g. a solution on another mesh
        interpolated, :func:`fem_core.adapt.transfer_velocity`): the iteration then runs the
        material's m_p only, from the viscosity of this field, without continuation. Not with
        pressure feedback.

    Raises
    ------
    ConvergenceError
        If ``max_iterations`` pass before the tolerance is met; carries the history.
    ValueError
        If ``initial_velocity`` has the wrong shape or comes with pressure feedback.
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
    # Largest yield pressure: scales the Nitsche penalty and the pressure part of the state.
    p_scale = max(float(np.abs(p_yield).max()), rheology.cohesion_Pa, 1e-300)
    tags = list(system.slip)
    # Slip walls whose Navier term uses the slip-layer shear rate |u_t| / beta.
    layer = [
        t
        for t in tags
        if system.slip_laws[t] in ("slip_layer", "coulomb") and 0.0 < system.slip[t][0] < np.inf
    ]
    coulomb = {t: system.wall_friction[t] for t in layer if system.slip_laws[t] == "coulomb"}

    def wall_viscosity(t: str, rate: np.ndarray, p_wall: np.ndarray, m_p: float) -> np.ndarray:
        """Viscosity of the slip layer: Coulomb walls use mu_w sigma_n as their yield stress."""
        if t in coulomb:
            return rheology.plastic_viscosity_Pa_s + _regularised_yield(
                rate, coulomb[t] * np.maximum(p_wall, 0.0), m_p
            )
        return rheology.apparent_viscosity(rate, p_wall, m_p)

    fps = {t: system.slip[t][2] for t in tags}
    history: list[float] = []
    stage_log: list[tuple[float, bool, int]] = []
    t_iter = 0.0
    smooth = _PressureFilter(system.pb, num.pressure_filter_m) if feedback_on else None

    # The fixed-point state: log-viscosities (elements, wall facets, slip layers) and, with
    # pressure feedback, the nodal (P1) yield pressure scaled to O(1).
    keys = [("mu", None)] + [("mu_f", t) for t in tags] + [("mu_s", t) for t in layer]
    shapes = {("mu", None): p_yield.shape}
    # The plate-friction coefficient is part of the accelerated state (lagged outside it, the
    # Picard iteration stalls at relative changes of about 1e-2 in a hopper).
    plates_on = plate_friction is not None and plate_friction.coefficient > 0.0
    if plates_on:
        keys.append(("fr", None))
        shapes["fr", None] = p_yield.shape

    def plate_coefficient(speed: np.ndarray, p_el: np.ndarray) -> np.ndarray:
        """``2 mu_w p / (W max(|u|, floor))`` (Pa s / m^2), floored to keep its log finite."""
        p_pos = np.maximum(p_el, 1e-9 * p_scale)
        return (
            2.0
            * plate_friction.coefficient
            * p_pos
            / (plate_friction.gap_m * np.sqrt(speed * speed + floor * floor))
        )

    for t in tags:
        shapes["mu_f", t] = shapes["mu_s", t] = p_yield_f[t].shape

    def yield_fields(p_nodes: np.ndarray) -> tuple[np.ndarray, dict]:
        """Yield pressure at the element and wall quadrature points from nodal values."""
        pn = np.maximum(p_nodes, 0.0)  # Anderson extrapolation may dip below zero
        return np.asarray(system.pb.interpolate(pn)), {
            t: np.asarray(fps[t].interpolate(pn)) for t in tags
        }

    def pack(fields: dict, p_nodes: np.ndarray | None) -> np.ndarray:
        parts = [np.log(fields[k]).ravel() for k in keys]
        if p_nodes is not None:
            parts.append(p_nodes / p_scale)
        return np.concatenate(parts)

    def unpack(y: np.ndarray, with_p: bool) -> tuple[dict, np.ndarray | None]:
        out, start = {}, 0
        for k in keys:
            n = int(np.prod(shapes[k]))
            out[k] = np.exp(y[start : start + n].reshape(shapes[k]))
            start += n
        return out, (y[start:] * p_scale if with_p else None)

    def targets(u: np.ndarray, p_el: np.ndarray, p_f: dict, m_p: float) -> dict:
        """Viscosities of the velocity ``u`` for the yield pressures given."""
        gd = shear_rate_from_strain(system.velocity_gradient(u))
        out = {("mu", None): rheology.apparent_viscosity(gd, p_el, m_p)}
        for t in tags:
            out["mu_f", t] = rheology.apparent_viscosity(system.facet_shear_rate(t, u), p_f[t], m_p)
        for t in layer:
            rate = system.slip_speed(t, u) / system.slip[t][0]
            out["mu_s", t] = wall_viscosity(t, rate, p_f[t], m_p)
        if plates_on:
            speed = np.sqrt(np.sum(np.asarray(system.ub.interpolate(u)) ** 2, axis=0))
            out["fr", None] = plate_coefficient(speed, p_el)
        return out

    x = np.zeros(system.ndofs)
    have_x = False
    m_list = _continuation(num, m_final, feedback_on)
    depth = num.feedback_anderson_depth if feedback_on else num.anderson_depth
    stage_tol = num.feedback_stage_tolerance if feedback_on else num.stage_tolerance
    if initial_velocity is not None:
        u0 = np.asarray(initial_velocity, dtype=float)
        if feedback_on:
            raise ValueError("initial_velocity cannot be combined with pressure feedback")
        if u0.shape != (system.nu,) or not np.all(np.isfinite(u0)):
            raise ValueError(
                f"initial_velocity needs {system.nu} finite values (P2 velocity dofs of this "
                f"mesh), got shape {u0.shape}"
            )
        m_list = [(float(m_final), False)]
        x[: system.nu] = u0
        x[system.fixed] = system.fixed_values
        have_x = True
    p_nodes = None  # nodal yield pressure of the feedback stages
    plateau = None

    # Start from the zero-shear-rate viscosity everywhere.
    m0 = m_list[0][0]
    start = {("mu", None): rheology.apparent_viscosity(np.zeros_like(p_yield), p_yield, m0)}
    for t in tags:
        v = rheology.apparent_viscosity(np.zeros_like(p_yield_f[t]), p_yield_f[t], m0)
        start["mu_f", t] = v
        if t in layer:
            start["mu_s", t] = wall_viscosity(t, np.zeros_like(p_yield_f[t]), p_yield_f[t], m0)
    if plates_on:
        start["fr", None] = plate_coefficient(np.full(p_yield.shape, velocity_scale_m_s), p_yield)
    y = pack(start, None)

    for s_index, (m_p, feedback) in enumerate(m_list):
        tol = num.tolerance if s_index == len(m_list) - 1 else stage_tol
        if feedback and p_nodes is None:
            # Switch the feedback on from the solved pressure of the converged field.
            p_nodes = smooth(x[system.nu : system.nu + system.np_])
            p_yield, p_yield_f = yield_fields(p_nodes)
        if have_x:
            # A new stage changes the target: restart the mixing from the current field.
            y = pack(targets(x[: system.nu], p_yield, p_yield_f, m_p), p_nodes)
        ys: list[np.ndarray] = []
        fs: list[np.ndarray] = []
        it_stage = 0
        while True:
            if len(history) >= num.max_iterations:
                raise ConvergenceError(
                    f"viscoplastic Picard iteration did not reach {num.tolerance:g} in "
                    f"{num.max_iterations} iterations (m_p={m_p:g} s, pressure feedback="
                    f"{feedback}; last change {history[-1]:.3g})",
                    history,
                )
            ti = time.perf_counter()
            state, p_state = unpack(y, feedback)
            if feedback:
                p_y, p_y_f = yield_fields(p_state)
            else:
                p_y, p_y_f = p_yield, p_yield_f
            friction = state["fr", None] if plates_on else None
            matrix = system.assemble(
                state["mu", None],
                {t: state["mu_f", t] for t in tags},
                friction,
                penalty_viscosity=rheology.max_viscosity(p_scale, m_p),
                slip_viscosity={
                    t: state["mu_s", t] if t in layer else state["mu_f", t] for t in tags
                },
            )
            # Inexact Picard: the linear solve need only be accurate relative to the current
            # nonlinear change (Eisenstat & Walker 1996, SIAM J. Sci. Comput. 17:16,
            # doi:10.1137/0917003), never looser than _KRYLOV_RTOL_MAX. Not with feedback:
            # the pressure of near-rigid zones amplifies the linear error.
            last = history[-1] if history else 1.0
            rtol = _KRYLOV_RTOL
            if not feedback:
                rtol = float(np.clip(_KRYLOV_FORCING * last, _KRYLOV_RTOL, _KRYLOV_RTOL_MAX))
            x_new = system.solve(matrix, rhs, reuse=num.reuse_factorisation, rtol=rtol)
            u = x_new[: system.nu]
            change = _rel_change(u, x[: system.nu]) if have_x else 1.0
            x, have_x = x_new, True
            p_next = None
            if feedback:
                p_next = smooth(x[system.nu : system.nu + system.np_])
                change = max(change, _rel_change(p_next, np.maximum(p_state, 0.0)))
                p_y, p_y_f = yield_fields(p_next)
            y = anderson_update(
                y,
                pack(targets(u, p_y, p_y_f, m_p), p_next),
                ys,
                fs,
                depth,
                num.relaxation,
            )
            t_iter += time.perf_counter() - ti
            history.append(float(change))
            it_stage += 1
            if it_stage >= 2 and change < tol:
                break
            # A plateau of the last stage: the median change of a window stays below
            # plateau_tolerance (a few nodes switching between clipped and not, or between
            # sticking and sliding, keep it above the tolerance).
            window = num.plateau_window
            if (
                num.plateau_tolerance is not None
                and s_index == len(m_list) - 1
                and it_stage >= 2 * window
            ):
                level = float(np.median(history[-window:]))
                if level < num.plateau_tolerance:
                    plateau = level
                    break
        if feedback:
            p_nodes = np.maximum(unpack(y, True)[1], 0.0)
            p_yield, p_yield_f = yield_fields(p_nodes)
        stage_log.append((float(m_p), feedback, it_stage))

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
        seconds_per_iteration=t_iter / max(len(history), 1),
        numerics=num,
        plateau=plateau,
    )


#: Tightest relative residual of the reused-factorisation GMRES solves: two orders below the
#: Picard tolerance on the velocity change, so that linear-solve error does not pollute it.
_KRYLOV_RTOL = 1e-6
#: Linear tolerance per unit of the last relative Picard change (the forcing term): fewer
#: LU factorisations at the same Picard count.
_KRYLOV_FORCING = 1e-1
#: Loosest relative residual of a linear solve.
_KRYLOV_RTOL_MAX = 1e-3


def _continuation(num: SolidNumerics, m_final: float, feedback: bool) -> list[tuple[float, bool]]:
    """The ``(m_p, pressure feedback on)`` stages of the continuation.

    Without feedback: ``m_start_s`` and geometric steps of at most ``m_factor`` up to
    ``m_final``. With feedback the yield pressure is lithostatic in the first stage only, at
    ``feedback_m_start_s``; the feedback then switches on at the same m_p and the continuation
    goes on with it in steps of at most ``feedback_m_factor`` (the fed-back pressure
    converges at small m_p, and each stage starts close to the next fixed point).
    """
    m0 = float(min(num.feedback_m_start_s if feedback else num.m_start_s, m_final))
    stages = [(m0, False)]
    if feedback:
        stages.append((m0, True))
    factor = num.feedback_m_factor if feedback else num.m_factor
    # Geometric steps of at most ``factor`` that land exactly on m_final (no tiny last step).
    n = int(np.ceil(np.log(m_final / m0) / np.log(factor) - 1e-9)) if m_final > m0 else 0
    stages += [(float(m0 * (m_final / m0) ** (k / n)), feedback) for k in range(1, n)]
    if n:
        stages.append((float(m_final), feedback))
    return stages


class _PressureFilter:
    """Clip at zero and smooth a P1 pressure: the yield pressure of the feedback.

    Solves ``(M + l^2 K) p_s = M max(p, 0)`` (M the P1 mass, K the stiffness matrix, natural
    boundaries), a Helmholtz filter of length ``l`` that conserves the integral of the clipped
    pressure and damps the node-to-node oscillation of the P1 pressure at the singular outlet
    and wall corners; ``l = 0`` only clips. The result is clipped again (the filter of a
    non-negative field can dip slightly below zero on obtuse triangles).
    """

    def __init__(self, pb, length_m: float) -> None:
        from skfem import BilinearForm
        from skfem.helpers import dot, grad

        @BilinearForm
        def mass(p, q, w):
            return p * q

        @BilinearForm
        def stiff(p, q, w):
            return dot(grad(p), grad(q))

        self.length_m = length_m
        if length_m > 0.0:
            import scipy.sparse.linalg as spla

            m = mass.assemble(pb).tocsc()
            self._mass = m
            self._lu = spla.splu((m + length_m**2 * stiff.assemble(pb)).tocsc())

    def __call__(self, p: np.ndarray) -> np.ndarray:
        clipped = np.maximum(p, 0.0)
        if self.length_m <= 0.0:
            return clipped
        return np.maximum(self._lu.solve(self._mass @ clipped), 0.0)


def _regularised_yield(rate: np.ndarray, yield_stress: np.ndarray, m_p: float) -> np.ndarray:
    """``tau (1 - exp(-m_p rate)) / rate`` (Pa s), the Papanastasiou form of a yield stress."""
    x = m_p * np.asarray(rate, dtype=float)
    safe = np.where(x > 1e-6, x, 1.0)
    ratio = np.where(x > 1e-6, -np.expm1(-safe) / safe, 1.0 - 0.5 * x + x * x / 6.0)
    return yield_stress * m_p * ratio


def _rel_change(new: np.ndarray, old: np.ndarray) -> float:
    return float(np.linalg.norm(new - old) / max(np.linalg.norm(new), 1e-300))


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
    domain: Domain2D,
    params: SolidParams,
    numerics: SolidNumerics | None = None,
    *,
    mesh: MeshTri | None = None,
    initial_velocity: np.ndarray | None = None,
    gas: GasResult | None = None,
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
    mesh : skfem.MeshTri, optional
        A triangulation of ``domain`` with its boundary tags (e.g. a solution-adapted one,
        :mod:`fem_core.adapt`); default: ``build_mesh(domain, numerics.mesh)``.
    initial_velocity : ndarray, optional
        Start velocity on that mesh (see :func:`solve_viscoplastic`).
    gas : GasResult, optional
        A gas solve on the same mesh (one-way coupling): its pressure gradient acts on the solid
        as the body force ``-grad p_gas`` (the drag of the interstitial gas, in the mixture
        momentum balance of Jackson 2000, The Dynamics of Fluidized Particles, ch. 2), and the
        starting yield pressure is the effective lithostatic ``rho_b g (z_top - z) - p_gas``.
        Check :func:`fem_core.drag.fluidised_fraction` first: where the upward drag exceeds the
        weight the bed is fluidised; there the drag on the solid is capped at the weight (the
        dense phase at incipient fluidisation, the excess gas in bubbles), so the yield
        pressure vanishes but the solid is not blown upwards.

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
    if mesh is None:
        mesh = build_mesh(domain, num.mesh, cache_dir=num.cache_dir)

    conditions: dict[str, BoundaryCondition] = {
        OUTLET: VelocityBC(outlet_profile(min(xa, xb), max(xa, xb), params.outlet_flux_m2_s))
    }
    friction = dict(params.wall_friction)
    for tag in mesh.boundaries:
        if tag in (OUTLET, TOP):
            continue
        if tag in friction:
            conditions[tag] = SlipWall(params.slip_length_m, "coulomb", friction[tag])
        else:
            conditions[tag] = SlipWall(params.slip_length_m, params.slip_viscosity)
    z_top = max(z for seg in domain.segments(TOP) for _, z in seg)
    rho_g = params.bulk_density_kg_m3 * params.gravity_m_s2

    body_force: Callable[[np.ndarray], np.ndarray] | np.ndarray

    def weight(x):
        return np.array([np.zeros_like(x[1]), -rho_g * np.ones_like(x[1])])

    def lithostatic(x):
        return rho_g * (z_top - x[1])

    body_force, initial = weight, lithostatic
    if gas is not None:
        basis = same_mesh_basis(gas, mesh)
        drag = -np.asarray(basis.interpolate(gas.pressure).grad)  # (2, ne, nq)
        # Where the upward drag exceeds the weight the dense phase stays at incipient
        # fluidisation and the excess gas bypasses it (two-phase theory, Toomey & Johnstone
        # 1952, Chem. Eng. Prog. 48:220): the drag on the solid is capped at the weight there.
        over = drag[1] > rho_g
        if over.any():
            drag[:, over] *= rho_g / drag[1, over]
        body_force = weight(np.asarray(basis.global_coordinates())) + drag

        p_gas_at = vertex_interpolator(mesh, gas.pressure[gas.basis.nodal_dofs[0]])

        def initial(x):
            return lithostatic(x) - p_gas_at(x)

    x0, x1, _, _ = domain.bounds
    descent = params.outlet_flux_m2_s / (x1 - x0)
    return solve_viscoplastic(
        mesh,
        conditions,
        params.rheology,
        body_force,
        initial,
        num,
        plate_friction=params.plate_friction,
        velocity_scale_m_s=descent,
        initial_velocity=initial_velocity,
    )

"""Physical contact parameters, numerical settings, and the time step derived from them.

Contact parameters are given in the mass-related form (Thornton 2015, Granular Dynamics, Contact
Mechanics and Particle System Simulations, doi:10.1007/978-3-319-18711-2; the form of the
MaxH2DR reports): collision time ``t_c``, normal restitution ``e``, stiffness ratio ``kappa``,
sliding friction ``mu`` and a rolling-friction coefficient ``mu_r``. For a pair of reduced mass
``m*`` the linear spring-dashpot follows from the undamped-oscillator solution of
``m* delta'' = -k_n delta - m* gamma_n delta'``:

    k_n = m* (pi^2 + ln^2 e) / t_c^2,   m* gamma_n = -2 m* ln(e) / t_c,   k_t = kappa k_n,

so every pair that uses one parameter set has the same collision time whatever its masses.

Normal-force clipping (LAMMPS ``limit_damping``): the spring-dashpot force turns attractive at
the end of a strongly damped collision, and the Coulomb cap ``mu |F_n|`` then lets friction act
while the spheres pull apart. With ``clip_normal_force`` the force is ``max(0, F_n)`` and the
contact ends where it reaches zero; the closed-form damping above then no longer gives the asked
``e``, so the damping ratio is solved from the clipped collision (:func:`clipped_restitution`,
Schwager & Poeschel 2007, doi:10.1007/s10035-007-0065-z), keeping ``k_n`` (and so the time
scale) of the unclipped form. Default: on for ``e < CLIP_BELOW_RESTITUTION``.

Rolling resistance: the engine takes a dimensionless coefficient ``mu_r`` and applies a torque of
magnitude ``mu_r R* |F_n|`` (``R*`` the reduced radius; wall pairs ``R* = r``); ``mu_r`` is a
coefficient, not a rolling-resistance length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ._kernels.contact import CLIP, GN, KN, LAW_SIZE, RESTITUTION, ROLL_CONSTANT, ROLL_EPSD

#: Restitution below which the normal force is clipped at zero by default.
CLIP_BELOW_RESTITUTION = 0.3

#: Fewest time steps per collision time the engine accepts: below about 20 the integrated
#: restitution and duration of a collision drift by several per cent.
MIN_STEPS_PER_COLLISION = 20


class TimeStepError(ValueError):
    """A requested time step is larger than the stability/accuracy limit."""


@dataclass(frozen=True)
class ContactParameters:
    """Mass-related contact parameters of one kind of pair (particle-particle or -wall).

    Parameters
    ----------
    friction : float
        Coulomb sliding friction coefficient mu [-].
    collision_time_s : float
        Collision (contact) duration t_c of a binary normal impact [s].
    restitution : float
        Normal coefficient of restitution e, 0 < e <= 1 [-].
    stiffness_ratio : float
        kappa = k_t / k_n [-]; 2/7 makes normal and tangential periods equal for solid spheres.
    rolling_friction : float
        Rolling-friction coefficient mu_r [-]: torque magnitude mu_r R* |F_n|; 0 disables it.
    rolling_model : {"constant", "epsd"}
        "constant": directional constant torque (Ai et al. 2011 model A); "epsd":
        elastic-plastic spring-dashpot (model C), with rolling stiffness 2.25 k_n mu_r^2 R*^2;
        rolling at full mobilisation it gives the constant torque, but its dashpot adds an
        impulse while a contact mobilises (see ``dem_core._kernels.contact``).
    rolling_damping_ratio : float
        EPSD dashpot as a fraction eta_r of the critical rolling damping [-].
    clip_normal_force : bool or None
        Clip the normal force at zero (no attraction while the spheres separate; LAMMPS
        ``limit_damping``), with the damping solved so that the clipped collision rebounds with
        ``restitution``. None (default): clip where ``restitution < CLIP_BELOW_RESTITUTION``.
    """

    friction: float
    collision_time_s: float
    restitution: float
    stiffness_ratio: float = 2.0 / 7.0
    rolling_friction: float = 0.0
    rolling_model: str = "constant"
    rolling_damping_ratio: float = 0.3
    clip_normal_force: bool | None = None

    def __post_init__(self) -> None:
        if self.rolling_model not in ("constant", "epsd"):
            raise ValueError(
                f"rolling_model must be 'constant' or 'epsd', got {self.rolling_model!r}"
            )
        if not self.collision_time_s > 0.0:
            raise ValueError(f"collision_time_s must be positive, got {self.collision_time_s}")
        if not 0.0 < self.restitution <= 1.0:
            raise ValueError(f"restitution must lie in (0, 1], got {self.restitution}")
        if self.friction < 0.0 or self.stiffness_ratio < 0.0 or self.rolling_friction < 0.0:
            raise ValueError("friction, stiffness_ratio and rolling_friction must be >= 0")

    @property
    def clips(self) -> bool:
        """Whether the normal force is clipped at zero (``clip_normal_force`` resolved)."""
        if self.clip_normal_force is None:
            return self.restitution < CLIP_BELOW_RESTITUTION
        return bool(self.clip_normal_force)

    def stiffness_per_mass(self) -> float:
        """k_n / m* = (pi^2 + ln^2 e) / t_c^2 [1/s^2]."""
        ln_e = math.log(self.restitution)
        return (math.pi**2 + ln_e**2) / self.collision_time_s**2

    def damping_ratio(self) -> float:
        """zeta = gamma_n / (2 omega_0), omega_0 = sqrt(k_n / m*) [-].

        Unclipped: ``-ln e / sqrt(pi^2 + ln^2 e)``; clipped: the root of
        ``clipped_restitution(zeta) = e`` (above 1, overdamped, for e < exp(-2) = 0.135).
        """
        if self.clips:
            return _clipped_damping_ratio(self.restitution)
        ln_e = math.log(self.restitution)
        return -ln_e / math.sqrt(math.pi**2 + ln_e**2)

    def damping_rate(self) -> float:
        """gamma_n [1/s]; the damping force is m* gamma_n v_n.

        Unclipped ``-2 ln(e) / t_c``; clipped ``2 zeta omega_0`` with the solved ratio."""
        if not self.clips:
            return -2.0 * math.log(self.restitution) / self.collision_time_s
        return 2.0 * self.damping_ratio() * math.sqrt(self.stiffness_per_mass())

    def force_time_s(self) -> float:
        """Duration of the compressive contact force of a binary normal impact [s].

        ``t_c`` unclipped; clipped, the time at which ``k_n delta + m* gamma_n v_n`` reaches
        zero (after it the spheres fly apart force-free), shorter than ``t_c``."""
        if not self.clips:
            return self.collision_time_s
        return _clipped_force_time(self.damping_ratio()) / math.sqrt(self.stiffness_per_mass())

    def normal_stiffness(self, reduced_mass_kg: float) -> float:
        """k_n [N/m] for a pair of reduced mass ``reduced_mass_kg``."""
        return reduced_mass_kg * self.stiffness_per_mass()

    def critical_time_s(self) -> float:
        """Shortest oscillation half-period of the contact [s].

        The normal half-period is t_c. The tangential spring acting on a rolling solid sphere
        has an effective mass 2/7 m*, so its half-period is t_c / sqrt(3.5 kappa) (undamped
        estimate); for kappa > 2/7 it is the shorter one and sets the step.
        With clipping the normal time is the force phase (:meth:`force_time_s`), which the
        steps per collision then resolve.
        """
        return min(
            self.force_time_s(),
            self.collision_time_s / max(1.0, math.sqrt(3.5 * self.stiffness_ratio)),
        )

    def as_array(self) -> np.ndarray:
        """Kernel layout ``[kn_coef, gn_coef, kappa, mu, mu_r, model, eta_r, clip, e]``,
        (LAW_SIZE,); ``e`` is carried for inverting the layout only."""
        out = np.array(
            [
                self.stiffness_per_mass(),
                self.damping_rate(),
                self.stiffness_ratio,
                self.friction,
                self.rolling_friction,
                ROLL_EPSD if self.rolling_model == "epsd" else ROLL_CONSTANT,
                self.rolling_damping_ratio,
                1.0 if self.clips else 0.0,
                self.restitution,
            ]
        )
        assert out.shape == (LAW_SIZE,)
        return out


@dataclass(frozen=True)
class Numerics:
    """Numerical settings, separate from the physics.

    Parameters
    ----------
    steps_per_collision : int
        Time steps per shortest contact half-period (>= MIN_STEPS_PER_COLLISION).
    skin_fraction : float
        Verlet skin as a fraction of the largest particle diameter.
    threads : int
        1 runs the serial build (bitwise reproducible, restartable exactly); more runs the
        ``prange`` build with that many threads and per-thread force buffers.
    time_step_s : float or None
        Optional explicit step [s], only accepted if not larger than the derived limit
        (for matching another code's step, e.g. a benchmark).
    sort_every_steps : int
        Reorder the particle arrays by list cell every this many steps (0: never), so that
        neighbours stay close in memory as the bed flows (as LAMMPS ``atom_modify sort``,
        whose default is also 1000). Invisible to users: :meth:`Simulation.array` and every
        index-taking method keep the original particle numbering.
    """

    steps_per_collision: int = 50
    skin_fraction: float = 0.3
    threads: int = 1
    time_step_s: float | None = None
    sort_every_steps: int = 1000

    def __post_init__(self) -> None:
        if self.steps_per_collision < MIN_STEPS_PER_COLLISION:
            raise TimeStepError(
                f"steps_per_collision={self.steps_per_collision} is below the minimum "
                f"{MIN_STEPS_PER_COLLISION} steps per collision time"
            )
        if not self.skin_fraction > 0.0:
            raise ValueError("skin_fraction must be positive")
        if self.threads < 1:
            raise ValueError("threads must be >= 1")
        if self.sort_every_steps < 0:
            raise ValueError(
                f"sort_every_steps must be >= 0 (0: never), got {self.sort_every_steps}"
            )


def time_step(laws: list[ContactParameters], numerics: Numerics) -> float:
    """The time step [s] for the given contact laws.

    ``dt = min(critical_time_s) / steps_per_collision``. An explicit ``numerics.time_step_s``
    is used if it does not exceed ``min(critical_time_s) / MIN_STEPS_PER_COLLISION``.

    Raises
    ------
    TimeStepError
        If the explicit step exceeds that limit.
    """
    t_crit = min(law.critical_time_s() for law in laws)
    dt = t_crit / numerics.steps_per_collision
    if numerics.time_step_s is not None:
        limit = t_crit / MIN_STEPS_PER_COLLISION
        # a relative tolerance so that t_c / 20 typed as a rounded decimal is accepted
        if numerics.time_step_s > limit * (1.0 + 1e-9):
            raise TimeStepError(
                f"time step {numerics.time_step_s:.6g} s exceeds the limit {limit:.6g} s "
                f"(shortest contact time {t_crit:.6g} s / {MIN_STEPS_PER_COLLISION} steps per "
                "collision)"
            )
        dt = float(numerics.time_step_s)
    return dt


def clipped_restitution(zeta: float) -> tuple[float, float]:
    """Restitution and force-phase duration of a clipped linear spring-dashpot impact.

    The overlap solves ``delta'' + 2 zeta w0 delta' + w0^2 delta = 0`` from ``delta = 0``,
    ``delta' = v0``; the clipped force ``k delta + c delta'`` reaches zero at ``w0 t*`` and
    the spheres leave with ``-delta'(t*)`` (Schwager & Poeschel 2007,
    doi:10.1007/s10035-007-0065-z). Closed forms: underdamped ``tan(w t*) = -2 zeta w w0 /
    (w0^2 - 2 zeta^2 w0^2)``; critical ``w0 t* = 2``, ``e = exp(-2)``; overdamped ``t* =
    ln((b + W) / (b - W)) / W`` with ``b = zeta w0``, ``W = w0 sqrt(zeta^2 - 1)``.

    Parameters
    ----------
    zeta : float
        Damping ratio ``gamma_n / (2 w0)`` [-], >= 0.

    Returns
    -------
    (float, float)
        Restitution ``e`` [-] and ``w0 t*`` [-] (t* in units of ``1 / w0``).
    """
    if zeta < 0.0:
        raise ValueError(f"damping ratio must be >= 0, got {zeta}")
    if abs(zeta - 1.0) < 1e-9:
        return math.exp(-2.0), 2.0
    if zeta < 1.0:
        w = math.sqrt(1.0 - zeta * zeta)
        wt = math.pi - math.atan2(2.0 * zeta * w, 1.0 - 2.0 * zeta * zeta)
        t = wt / w
        e = -math.exp(-zeta * t) * (math.cos(wt) - zeta / w * math.sin(wt))
        return e, t
    big = math.sqrt(zeta * zeta - 1.0)
    t = math.log((zeta + big) / (zeta - big)) / big
    r1 = -zeta + big
    r2 = -zeta - big
    e = -(r1 * math.exp(r1 * t) - r2 * math.exp(r2 * t)) / (2.0 * big)
    return e, t


@lru_cache(maxsize=256)
def _clipped_damping_ratio(e: float) -> float:
    """The damping ratio whose clipped impact rebounds with ``e`` (bisection; e decreases
    monotonically from 1 at zeta = 0 to 0 as zeta grows, about 1 / (4 zeta^2))."""
    if e >= 1.0:
        return 0.0
    lo, hi = 0.0, 1.0
    while clipped_restitution(hi)[0] > e:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if clipped_restitution(mid)[0] > e:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-15 * hi:
            break
    return 0.5 * (lo + hi)


def _clipped_force_time(zeta: float) -> float:
    """``w0 t*`` of the clipped impact with damping ratio ``zeta``."""
    return clipped_restitution(zeta)[1]


def _integrated_clipped_restitution(zeta: float, h: float, n_phases: int = 8) -> float:
    """Rebound of the clipped impact as the engine integrates it, mean over onset phases.

    The reduced two-body problem in units of ``1 / omega_0``: velocity Verlet with step ``h``
    (``omega_0 dt``), the dashpot on the half-step velocity, weighted by ``(tau + h/2) / h``
    in the first contact step, the force clipped at zero (``dem_core._kernels.contact``).
    """
    total = 0.0
    for p in range(n_phases):
        x = -h * (1.0 + (p + 0.5) / n_phases)  # gap (negative: apart), relative speed 1
        v = 1.0
        a = 0.0
        for _ in range(int(20.0 / h) + 10):
            v += 0.5 * h * a
            x += h * v
            a = 0.0
            if x > 0.0:
                damp = 2.0 * zeta * v
                if x < abs(v) * h:
                    damp *= (x / abs(v) + 0.5 * h) / h
                a = -max(x + damp, 0.0)
            v += 0.5 * h * a
            if x <= 0.0 and v < 0.0:
                break
        total += -v
    return total / n_phases


@lru_cache(maxsize=256)
def discrete_clipped_damping_ratio(e: float, h: float) -> float:
    """The damping ratio whose clipped impact, integrated at ``h = omega_0 dt``, rebounds with
    ``e`` on average over contact-onset phases (bisection on the integrated restitution).

    The half-step velocity in the dashpot makes the integrated rebound an O(dt) fraction
    higher or lower than the closed form (:func:`clipped_restitution`); solving the damping for
    the scheme itself removes that bias at any admissible step.
    """
    if e >= 1.0:
        return 0.0
    lo, hi = 0.0, 1.0
    while _integrated_clipped_restitution(hi, h) > e:
        hi *= 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if _integrated_clipped_restitution(mid, h) > e:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-10 * hi:
            break
    return 0.5 * (lo + hi)


def law_row_for_step(row: np.ndarray, dt: float) -> np.ndarray:
    """A kernel law row (``ContactParameters.as_array``) with a clipped law's damping solved
    for the integration step ``dt`` [s] (:func:`discrete_clipped_damping_ratio`); unclipped
    rows are returned unchanged (a copy)."""
    out = np.array(row, dtype=float)
    if out[CLIP] != 0.0:
        w0 = math.sqrt(out[KN])
        out[GN] = 2.0 * discrete_clipped_damping_ratio(float(out[RESTITUTION]), w0 * dt) * w0
    return out

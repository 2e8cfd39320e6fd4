"""Physical contact parameters, numerical settings, and the time step derived from them.

Contact parameters are given in the mass-related form (Thornton 2015, Granular Dynamics, Contact
Mechanics and Particle System Simulations, doi:10.1007/978-3-319-18711-2; the form of the
MaxH2DR reports): collision time ``t_c``, normal restitution ``e``, stiffness ratio ``kappa``,
sliding friction ``mu`` and a rolling-friction coefficient ``mu_r``. For a pair of reduced mass
``m*`` the linear spring-dashpot follows from the undamped-oscillator solution of
``m* delta'' = -k_n delta - m* gamma_n delta'``:

    k_n = m* (pi^2 + ln^2 e) / t_c^2,   m* gamma_n = -2 m* ln(e) / t_c,   k_t = kappa k_n,

so every pair that uses one parameter set has the same collision time whatever its masses.

Rolling resistance: the engine takes a dimensionless coefficient ``mu_r`` and applies a torque of
magnitude ``mu_r R* |F_n|`` (``R*`` the reduced radius; wall pairs ``R* = r``); ``mu_r`` is a
coefficient, not a rolling-resistance length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._kernels.contact import LAW_SIZE, ROLL_CONSTANT, ROLL_EPSD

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
    """

    friction: float
    collision_time_s: float
    restitution: float
    stiffness_ratio: float = 2.0 / 7.0
    rolling_friction: float = 0.0
    rolling_model: str = "constant"
    rolling_damping_ratio: float = 0.3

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

    def stiffness_per_mass(self) -> float:
        """k_n / m* = (pi^2 + ln^2 e) / t_c^2 [1/s^2]."""
        ln_e = math.log(self.restitution)
        return (math.pi**2 + ln_e**2) / self.collision_time_s**2

    def damping_rate(self) -> float:
        """gamma_n = -2 ln(e) / t_c [1/s]; the damping force is m* gamma_n v_n."""
        return -2.0 * math.log(self.restitution) / self.collision_time_s

    def normal_stiffness(self, reduced_mass_kg: float) -> float:
        """k_n [N/m] for a pair of reduced mass ``reduced_mass_kg``."""
        return reduced_mass_kg * self.stiffness_per_mass()

    def critical_time_s(self) -> float:
        """Shortest oscillation half-period of the contact [s].

        The normal half-period is t_c. The tangential spring acting on a rolling solid sphere
        has an effective mass 2/7 m*, so its half-period is t_c / sqrt(3.5 kappa) (undamped
        estimate); for kappa > 2/7 it is the shorter one and sets the step.
        """
        return self.collision_time_s / max(1.0, math.sqrt(3.5 * self.stiffness_ratio))

    def as_array(self) -> np.ndarray:
        """Kernel layout ``[kn_coef, gn_coef, kappa, mu, mu_r, model, eta_r]``, (LAW_SIZE,)."""
        out = np.array(
            [
                self.stiffness_per_mass(),
                self.damping_rate(),
                self.stiffness_ratio,
                self.friction,
                self.rolling_friction,
                ROLL_EPSD if self.rolling_model == "epsd" else ROLL_CONSTANT,
                self.rolling_damping_ratio,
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

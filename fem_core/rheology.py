"""Viscoplastic rheology: the Bingham-Papanastasiou apparent viscosity.

The granular bulk is a Bingham fluid with a pressure-dependent (Drucker-Prager type) yield stress,
regularised after Papanastasiou (1987, J. Rheol. 31:385, doi:10.1122/1.549926):

    tau_y = c + max(p, 0) sin(phi),
    mu_app = mu_p + tau_y (1 - exp(-m_p gamma_dot)) / gamma_dot,

with ``gamma_dot = sqrt(2 D:D)`` the shear-rate magnitude of the strain-rate tensor ``D``. The
pressure-dependent yield follows the continuum silo models of e.g. Staron, Lagree & Popinet
(2012, Phys. Fluids 24:103301, doi:10.1063/1.4757390).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Below this value of m_p * gamma_dot the series 1 - x/2 + x^2/6 replaces (1 - e^-x)/x.
_SERIES_LIMIT = 1e-6


@dataclass(frozen=True)
class BinghamPapanastasiou:
    """Parameters of the regularised Bingham law with pressure-dependent yield stress.

    Parameters
    ----------
    friction_angle_rad : float
        Internal friction angle phi (rad), in [0, pi/2).
    plastic_viscosity_Pa_s : float
        Plastic viscosity mu_p (Pa s), positive.
    papanastasiou_m_s : float
        Regularisation time m_p (s), positive; the law tends to ideal Bingham as m_p -> inf.
    cohesion_Pa : float
        Pressure-independent part c of the yield stress (Pa), >= 0 (0 for dry pellets).
    """

    friction_angle_rad: float
    plastic_viscosity_Pa_s: float
    papanastasiou_m_s: float
    cohesion_Pa: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.friction_angle_rad < 0.5 * np.pi:
            raise ValueError(f"friction angle {self.friction_angle_rad} rad not in [0, pi/2)")
        if not self.plastic_viscosity_Pa_s > 0.0:
            raise ValueError("plastic_viscosity_Pa_s must be positive")
        if not self.papanastasiou_m_s > 0.0:
            raise ValueError("papanastasiou_m_s must be positive")
        if not self.cohesion_Pa >= 0.0:
            raise ValueError("cohesion_Pa must be >= 0")

    def yield_stress(self, pressure_Pa: np.ndarray) -> np.ndarray:
        """Yield stress ``c + max(p, 0) sin(phi)`` (Pa) for a mean pressure ``p`` (Pa)."""
        return self.cohesion_Pa + np.maximum(pressure_Pa, 0.0) * np.sin(self.friction_angle_rad)

    def apparent_viscosity(
        self,
        shear_rate_1_s: np.ndarray,
        pressure_Pa: np.ndarray,
        papanastasiou_m_s: float | None = None,
    ) -> np.ndarray:
        """Apparent viscosity (Pa s).

        Parameters
        ----------
        shear_rate_1_s : ndarray
            ``gamma_dot = sqrt(2 D:D)`` (1/s), >= 0.
        pressure_Pa : ndarray
            Mean pressure (Pa), same shape; negative values give the cohesion-only yield stress.
        papanastasiou_m_s : float, optional
            Overrides m_p (s), for continuation.
        """
        m = self.papanastasiou_m_s if papanastasiou_m_s is None else papanastasiou_m_s
        x = m * np.asarray(shear_rate_1_s, dtype=float)
        # (1 - exp(-x)) / x, written with expm1 and a series near 0 to avoid cancellation.
        safe = np.where(x > _SERIES_LIMIT, x, 1.0)
        ratio = np.where(x > _SERIES_LIMIT, -np.expm1(-safe) / safe, 1.0 - 0.5 * x + x * x / 6.0)
        return self.plastic_viscosity_Pa_s + self.yield_stress(pressure_Pa) * m * ratio

    def tangent(
        self,
        shear_rate_1_s: np.ndarray,
        pressure_Pa: np.ndarray,
        papanastasiou_m_s: float | None = None,
    ) -> np.ndarray:
        """``gamma_dot * d mu_app / d gamma_dot`` (Pa s), the shear-thinning part of the Jacobian.

        Equals ``tau_y m_p (exp(-x) - (1 - exp(-x)) / x)`` with ``x = m_p gamma_dot``; it lies in
        ``(-tau_y m_p, 0]`` so that ``mu_app + gamma_dot mu_app' = mu_p + tau_y m_p exp(-x) > 0``.
        """
        m = self.papanastasiou_m_s if papanastasiou_m_s is None else papanastasiou_m_s
        x = m * np.asarray(shear_rate_1_s, dtype=float)
        safe = np.where(x > _SERIES_LIMIT, x, 1.0)
        bracket = np.where(
            x > _SERIES_LIMIT, np.exp(-safe) + np.expm1(-safe) / safe, -0.5 * x + x * x / 3.0
        )
        return self.yield_stress(pressure_Pa) * m * bracket

    def max_viscosity(self, pressure_Pa: float, papanastasiou_m_s: float | None = None) -> float:
        """Apparent viscosity at zero shear rate, ``mu_p + tau_y m_p`` (Pa s)."""
        m = self.papanastasiou_m_s if papanastasiou_m_s is None else papanastasiou_m_s
        return float(self.plastic_viscosity_Pa_s + self.yield_stress(np.asarray(pressure_Pa)) * m)


def shear_rate_from_strain(strain) -> np.ndarray:
    """Shear-rate magnitude ``sqrt(2 D:D)`` (1/s) from the strain-rate components.

    ``D:D = e_xx^2 + e_zz^2 + 2 e_xz^2`` for the symmetric plane tensor ``D``.

    Parameters
    ----------
    strain : ndarray or sequence of three arrays, shape (3, ...)
        ``(e_xx, e_zz, e_xz)`` (1/s).
    """
    e_xx, e_zz, e_xz = strain[0], strain[1], strain[2]
    return np.sqrt(2.0 * (e_xx * e_xx + e_zz * e_zz + 2.0 * e_xz * e_xz))


def shear_rate(grad_u: np.ndarray) -> np.ndarray:
    """Shear-rate magnitude ``sqrt(2 D:D)`` (1/s) from a velocity gradient.

    Parameters
    ----------
    grad_u : ndarray, shape (2, 2, ...)
        ``grad_u[i, j] = du_i/dx_j`` (1/s).
    """
    e_xz = 0.5 * (grad_u[0, 1] + grad_u[1, 0])
    return shear_rate_from_strain((grad_u[0, 0], grad_u[1, 1], e_xz))

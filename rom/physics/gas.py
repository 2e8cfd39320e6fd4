"""Thermophysical properties of the process gas (dry air, as in the cold rigs).

Density follows the ideal-gas law and dynamic viscosity Sutherland's law, so a user gives the
gas temperature and pressure and never types a density or a viscosity.
"""

from __future__ import annotations

import math

#: Universal gas constant [J/(mol K)] (CODATA 2018, exact).
R_UNIVERSAL = 8.314462618
#: Molar mass of dry air [kg/mol] (ISO 2533 standard atmosphere).
M_AIR = 0.0289644
#: Sutherland reference viscosity of air [Pa s] at T_REF.
SUTHERLAND_MU_REF = 1.716e-5
#: Sutherland reference temperature [K].
SUTHERLAND_T_REF = 273.15
#: Sutherland constant of air [K].
SUTHERLAND_S = 110.4

#: Range of validity used for input checks [K]: Sutherland's law for air holds within a few
#: per cent from about 170 K to 1900 K (White, Viscous Fluid Flow, 3rd ed., Table 1-2).
T_RANGE_K = (170.0, 1900.0)


def air_density(temperature_K: float, pressure_Pa: float) -> float:
    """Density of dry air from the ideal-gas law.

    Parameters
    ----------
    temperature_K : float
        Absolute temperature [K].
    pressure_Pa : float
        Absolute pressure [Pa].

    Returns
    -------
    float
        Density [kg/m^3], ``p M / (R T)``.
    """
    if temperature_K <= 0.0 or pressure_Pa <= 0.0:
        raise ValueError(
            f"air_density needs T > 0 K and p > 0 Pa, got T={temperature_K} K, p={pressure_Pa} Pa"
        )
    return pressure_Pa * M_AIR / (R_UNIVERSAL * temperature_K)


def air_viscosity(temperature_K: float) -> float:
    """Dynamic viscosity of air by Sutherland's law.

    ``mu = mu_ref (T/T_ref)^(3/2) (T_ref + S)/(T + S)``; Sutherland, Phil. Mag. 36 (1893) 507,
    doi:10.1080/14786449308620508, with the air constants of White, Viscous Fluid Flow.

    Parameters
    ----------
    temperature_K : float
        Absolute temperature [K].

    Returns
    -------
    float
        Dynamic viscosity [Pa s].
    """
    if temperature_K <= 0.0:
        raise ValueError(f"air_viscosity needs T > 0 K, got {temperature_K} K")
    ratio = temperature_K / SUTHERLAND_T_REF
    return (
        SUTHERLAND_MU_REF
        * ratio
        * math.sqrt(ratio)
        * (SUTHERLAND_T_REF + SUTHERLAND_S)
        / (temperature_K + SUTHERLAND_S)
    )

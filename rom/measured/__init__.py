"""Measured data: the exchange-format reader, its findings, and closed forms against the tables."""

from rom.measured.materials import GENERIC_RHEOLOGY_SOURCE, PAIRS
from rom.measured.measurements import CONSISTENCY_TOLERANCE, ERGUN_PLAUSIBLE_FACTOR
from rom.measured.reader import builtin_data, builtin_material, load_measured
from rom.measured.schema import (
    DP_STD_REPORTED_TO_PA_M,
    KINDS,
    SEVERITIES,
    TEXT_UNITS,
    UNITS,
    Column,
    DescentProfilePoint,
    DescentSummary,
    DischargePoint,
    Extra,
    Finding,
    MeasuredData,
    MeasuredDataError,
    MinimumOpening,
    PressureDropPoint,
)

__all__ = [
    "CONSISTENCY_TOLERANCE",
    "Column",
    "DP_STD_REPORTED_TO_PA_M",
    "DescentProfilePoint",
    "DescentSummary",
    "DischargePoint",
    "ERGUN_PLAUSIBLE_FACTOR",
    "Extra",
    "Finding",
    "GENERIC_RHEOLOGY_SOURCE",
    "KINDS",
    "MeasuredData",
    "MeasuredDataError",
    "MinimumOpening",
    "PAIRS",
    "PressureDropPoint",
    "SEVERITIES",
    "TEXT_UNITS",
    "UNITS",
    "builtin_data",
    "builtin_material",
    "load_measured",
]

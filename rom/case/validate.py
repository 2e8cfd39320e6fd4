"""Validation of case values: the error type, the range check and the provenance check.

Every case object validates itself on construction: a non-physical value raises
:class:`CaseError` naming the field, the value and the allowed range.
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any


class CaseError(ValueError):
    """A case value is non-physical or inconsistent; the message names field and allowed range."""


def require(
    owner: str,
    name: str,
    value: float,
    lo: float,
    hi: float,
    unit: str,
    *,
    lo_inclusive: bool = False,
    hi_inclusive: bool = True,
    why: str = "",
) -> None:
    """Raise :class:`CaseError` unless ``lo < value <= hi`` (inclusiveness configurable)."""
    ok_lo = value >= lo if lo_inclusive else value > lo
    ok_hi = value <= hi if hi_inclusive else value < hi
    if not (math.isfinite(value) and ok_lo and ok_hi):
        left = "[" if lo_inclusive else "("
        right = "]" if hi_inclusive else ")"
        unit_s = f" {unit}" if unit else ""
        reason = f": {why}" if why else ""
        raise CaseError(
            f"{owner}.{name} = {value:g}{unit_s} is outside the allowed range "
            f"{left}{lo:g}, {hi:g}{right}{unit_s}{reason}"
        )


def check_sources(owner: str, obj: Any, sources: tuple[tuple[str, str], ...]) -> None:
    """Check that provenance names real fields, and store it sorted (canonical, hashable)."""
    names = {f.name for f in fields(obj) if f.name != "sources"}
    for key, _ in sources:
        if key not in names:
            raise CaseError(
                f"{owner}.sources names unknown field {key!r}; allowed: {', '.join(sorted(names))}"
            )
    object.__setattr__(obj, "sources", tuple(sorted(tuple(p) for p in sources)))

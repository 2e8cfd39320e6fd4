"""The CSV table reader: columns matched by quantity and unit, values in SI, bad rows flagged."""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rom.measured.schema import (
    DIMENSIONLESS_MAX,
    KINDS,
    PHYSICAL_RANGE,
    POSITIVE_COLUMNS,
    UNITS,
    Column,
    Finding,
    MeasuredDataError,
)

#: One read row: base column name -> SI value or text, plus ``_line`` and ``_extra``.
Row = dict[str, Any]


@dataclass(frozen=True)
class Table:
    """Rows of one CSV file (base name -> SI value or text, plus ``_line`` and ``_extra``);
    ``columns`` maps each base name read to the header it came from (its unit suffix)."""

    file: str
    rows: tuple[Row, ...]
    columns: tuple[tuple[str, str], ...] = ()

    def header_of(self, base: str) -> str:
        """The header of the column read for ``base`` ("" when absent)."""
        return dict(self.columns).get(base, "")


def _out_of_range(col: Column, si: float) -> str:
    """Why an SI value cannot be a value of ``col`` ("" when it can)."""
    if col.dimension is None:
        if abs(si) > DIMENSIONLESS_MAX:
            return f"magnitude above {DIMENSIONLESS_MAX:g}"
        return ""
    lo, hi = PHYSICAL_RANGE[col.dimension]
    if col.base in POSITIVE_COLUMNS and si <= 0.0:
        return "not positive"
    if not lo <= si <= hi:
        return f"outside the possible {col.dimension} range [{lo:g}, {hi:g}] (SI)"
    return ""


def _match_columns(file: str, header: list[str], spec: tuple[Column, ...]) -> dict[str, tuple]:
    """Map each spec column to (header name, factor, offset); raise on missing/bad units."""
    mapping: dict[str, tuple] = {}
    used: set[str] = set()
    for col in spec:
        if col.dimension is None:
            if col.base in header:
                mapping[col.base] = (col.base, 1.0, 0.0)
                used.add(col.base)
            continue
        found = [
            (h, *UNITS[col.dimension][h[len(col.base) + 1 :]])
            for h in header
            if h.startswith(col.base + "_") and h[len(col.base) + 1 :] in UNITS[col.dimension]
        ]
        if len(found) > 1:
            raise MeasuredDataError(
                f"{file}: quantity {col.base!r} appears in several columns "
                f"({', '.join(f[0] for f in found)}); give it once"
            )
        if found:
            mapping[col.base] = found[0]
            used.add(found[0][0])
    for col in spec:
        if col.required and col.base not in mapping:
            allowed = (
                ", ".join(f"{col.base}_{u}" for u in UNITS[col.dimension])
                if col.dimension
                else col.base
            )
            near = [h for h in header if h.startswith(col.base) and h not in used]
            hint = f"; found {', '.join(near)} (unit not allowed)" if near else ""
            raise MeasuredDataError(
                f"{file}: required column for {col.base!r} is missing{hint}; allowed: {allowed}"
            )
    return mapping


def read_table(
    folder: Path, file: str, findings: list[Finding], *, required_file: bool = False
) -> Table | None:
    path = folder / file
    if not path.is_file():
        if required_file:
            raise MeasuredDataError(
                f"{folder}: {file} is missing; a measured-data folder needs it "
                f"(known files: {', '.join(KINDS)})"
            )
        return None
    spec = KINDS[file]
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            header = [h.strip() for h in next(reader, [])]
            lines = list(reader)
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise MeasuredDataError(f"{path}: cannot be read as CSV: {exc}") from exc
    if not header:
        raise MeasuredDataError(f"{path}: empty file; a header row is needed")
    mapping = _match_columns(file, header, spec)
    used = {m[0] for m in mapping.values()}
    extras = [h for h in header if h not in used]
    rows: list[Row] = []
    for lineno, cells in enumerate(lines, start=2):
        if not any(c.strip() for c in cells):
            continue
        if len(cells) != len(header):
            findings.append(
                Finding(
                    "warning",
                    "unreadable",
                    file,
                    f"line {lineno}",
                    f"{len(cells)} cells for {len(header)} columns; row skipped",
                )
            )
            continue
        raw = dict(zip(header, (c.strip() for c in cells), strict=False))
        row: Row = {"_line": lineno}
        ok = True
        for col in spec:
            if col.base not in mapping:
                row[col.base] = None
                continue
            name, factor, offset = mapping[col.base]
            text = raw[name]
            if not col.numeric:
                row[col.base] = text if text else None
                if col.required and not text:
                    ok = False
                    findings.append(
                        Finding(
                            "warning",
                            "unreadable",
                            file,
                            f"line {lineno}",
                            f"required {name} is empty; row skipped",
                        )
                    )
                continue
            if not text:
                row[col.base] = None
                if col.required:
                    ok = False
                    findings.append(
                        Finding(
                            "warning",
                            "missing",
                            file,
                            f"line {lineno}",
                            f"required value {name} is empty; row skipped",
                        )
                    )
                continue
            try:
                value = float(text)
            except ValueError:
                ok = False
                findings.append(
                    Finding(
                        "warning",
                        "unreadable",
                        file,
                        f"line {lineno}",
                        f"{name} = {text!r} is not a number; row skipped",
                    )
                )
                continue
            if not math.isfinite(value):
                ok = False
                findings.append(
                    Finding(
                        "warning",
                        "unreadable",
                        file,
                        f"line {lineno}",
                        f"{name} = {text!r} is not finite; row skipped",
                    )
                )
                continue
            si = value * factor + offset
            why = _out_of_range(col, si)
            if why:
                ok = False
                findings.append(
                    Finding(
                        "warning",
                        "implausible",
                        file,
                        f"line {lineno}",
                        f"{name} = {text} is {why}: a unit or transcription error; row skipped",
                    )
                )
                continue
            row[col.base] = si
        row["_extra"] = tuple((h, raw[h]) for h in extras)
        if ok:
            rows.append(row)
    return Table(file, tuple(rows), tuple((k, v[0]) for k, v in mapping.items()))


def row_where(row: Mapping[str, Any]) -> str:
    cid = row.get("case_id")
    return str(cid) if cid else f"line {row['_line']}"


def as_int(value: Any) -> int | None:
    return None if value is None else int(round(float(value)))

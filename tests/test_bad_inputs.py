"""The bad-input corpus: every item ends in exit 0 or in exit 2 with one line, never a traceback.

Hundreds of bad inputs, each one mutation of a good input of the repository (the demonstrator
case, the shared measured tables, the test-sized sweep specs, a tiny trained model and its
dataset, command-line options), are replayed in-process with click's test runner against the
``shaftrom`` command tree, each under a time limit. An item expects ``"error"`` (exit 2, one line
on stderr starting ``shaftrom: error:``, optionally containing a phrase), ``"ok"`` (exit 0) or
``"either"`` (exit 0, or exit 2 with one line: a value that may be valid). A few items run as
real subprocesses to check the process-level behaviour (exit status, stderr, no traceback).
Data files of the corpus are in ``tests/corpus``.
"""

from __future__ import annotations

import json
import math
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import pytest
import tomli_w
from click.testing import CliRunner

REPO = Path(__file__).resolve().parents[1]
CORPUS = Path(__file__).resolve().parent / "corpus"
MEASURED = REPO / "datasets" / "measured"
SPECS = Path(__file__).resolve().parent / "data" / "specs"
#: Wall-clock limit of one in-process item [s]: nothing in the corpus solves more than a
#: 16-sample closed-form sweep, so a longer run is a hang.
ITEM_LIMIT_S = 30.0


@dataclass(frozen=True)
class Item:
    """One corpus item: a builder of the command line (given a work folder and the shared
    fixtures), the expected outcome and an optional phrase of the error message."""

    id: str
    cls: str
    build: Callable[[Path, dict], list[str]]
    expect: str = "error"
    phrase: str = ""


# --------------------------------------------------------------------------------------------
# Case files
# --------------------------------------------------------------------------------------------


def _demonstrator_doc() -> dict:
    from rom.case.defaults import demonstrator_case

    return tomllib.loads(demonstrator_case().to_toml())


def _demonstrator_toml() -> str:
    from rom.case.defaults import demonstrator_case

    return demonstrator_case().to_toml()


def _numeric_paths(doc: object, prefix: tuple = ()) -> list[tuple]:
    out: list[tuple] = []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _numeric_paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _numeric_paths(v, (*prefix, i))
    elif isinstance(doc, int | float) and not isinstance(doc, bool):
        out.append(prefix)
    return out


def _set(doc: object, path: tuple, value: object) -> None:
    for k in path[:-1]:
        doc = doc[k]  # type: ignore[index]
    doc[path[-1]] = value  # type: ignore[index]


def _case_item(path: tuple, label: str, value: object, expect: str) -> Item:
    def build(tmp: Path, shared: dict) -> list[str]:
        doc = _demonstrator_doc()
        _set(doc, path, value)
        f = tmp / "case.toml"
        f.write_text(tomli_w.dumps(doc), encoding="utf-8")
        return ["case", "show", str(f)]

    return Item(f"case-{'.'.join(map(str, path))}={label}", "case file", build, expect)


def _case_text_item(name: str, text: str | bytes, phrase: str = "") -> Item:
    def build(tmp: Path, shared: dict) -> list[str]:
        f = tmp / "case.toml"
        if isinstance(text, bytes):
            f.write_bytes(text)
        else:
            f.write_text(text, encoding="utf-8")
        return ["case", "show", str(f)]

    return Item(f"case-{name}", "case file", build, "error", phrase)


def case_items() -> list[Item]:
    items = []
    for path in _numeric_paths(_demonstrator_doc()):
        # not a number, or not finite: never a valid case value
        for label, value in (
            ("nan", math.nan),
            ("inf", math.inf),
            ("-inf", -math.inf),
            ("text", "abc"),
            ("bool", True),
        ):
            items.append(_case_item(path, label, value, "error"))
        # numbers that may be valid for some fields: a result or a one-line refusal
        for label, value in (("neg", -1.0), ("zero", 0.0), ("huge", 1e300)):
            items.append(_case_item(path, label, value, "either"))
    items += [
        _case_text_item("empty", ""),
        _case_text_item("binary", bytes(range(256))),
        _case_text_item(
            "latin1", (CORPUS / "case_latin1.toml").read_bytes(), "case.toml: not UTF-8"
        ),
        _case_text_item("syntax", "name = \n[geometry\n", "TOML"),
        # a missing discharge is refused, never replaced by a Beverloo estimate
        _case_text_item(
            "missing-discharge",
            "\n".join(
                line
                for line in _demonstrator_toml().splitlines()
                if not line.startswith("discharge_rate_m3_s = 0")
            ),
            "discharge",
        ),
        _case_text_item("unknown-top-key", 'name = "x"\nbogus = 1\n'),
        _case_text_item("geometry-not-table", 'name = "x"\ngeometry = 3\n'),
        _case_text_item("material-list", 'name = "x"\nmaterial = [1, 2]\n'),
        Item(
            "case-missing-file",
            "case file",
            lambda tmp, shared: ["case", "show", str(tmp / "nope.toml")],
            phrase="does not exist",
        ),
        Item(
            "case-is-a-folder",
            "case file",
            lambda tmp, shared: ["case", "show", str(tmp)],
        ),
        Item(
            "case-save-unwritable",
            "case file",
            lambda tmp, shared: ["case", "show", "--save", str(_a_file(tmp) / "c.toml")],
            phrase="--save",
        ),
        Item(
            "case-save-into-folder",
            "case file",
            lambda tmp, shared: ["case", "show", "--save", str(tmp)],
            phrase="is a directory",
        ),
    ]
    return items


def _a_file(tmp: Path) -> Path:
    f = tmp / "plain_file"
    f.write_text("x", encoding="utf-8")
    return f


# --------------------------------------------------------------------------------------------
# Measured folders
# --------------------------------------------------------------------------------------------


def _measured_copy(tmp: Path) -> Path:
    dst = tmp / "measured"
    shutil.copytree(MEASURED, dst)
    return dst


def _csv_rows(path: Path) -> list[list[str]]:
    return [line.split(",") for line in path.read_text(encoding="utf-8").splitlines()]


def _write_rows(path: Path, rows: list[list[str]]) -> None:
    path.write_text("\n".join(",".join(r) for r in rows) + "\n", encoding="utf-8")


def _cell_item(file: str, column: str, row: int, label: str, value: str, cmd: str) -> Item:
    def build(tmp: Path, shared: dict) -> list[str]:
        folder = _measured_copy(tmp)
        rows = _csv_rows(folder / file)
        j = rows[0].index(column)
        rows[1 + row][j] = value
        _write_rows(folder / file, rows)
        return [cmd, str(folder), "--json", str(tmp / "out.json")]

    return Item(
        f"measured-{cmd}-{file}:{column}[{row}]={label}", "measured folder", build, "either"
    )


def _measured_numeric_columns() -> list[tuple[str, str]]:
    out = []
    for f in sorted(MEASURED.glob("*.csv")):
        rows = _csv_rows(f)
        for j, name in enumerate(rows[0]):
            try:
                float(rows[1][j])
            except (ValueError, IndexError):
                continue
            out.append((f.name, name))
    return out


def _folder_item(name: str, mutate: Callable[[Path], None], phrase: str = "") -> Item:
    def build(tmp: Path, shared: dict) -> list[str]:
        folder = _measured_copy(tmp)
        mutate(folder)
        return ["measured", "check", str(folder)]

    return Item(f"measured-{name}", "measured folder", build, "error", phrase)


def _flag_item(name: str, file: str, mutate: Callable[[list[list[str]]], None], flag: str) -> Item:
    """A measured folder the reader accepts with a finding that names ``flag``."""

    def build(tmp: Path, shared: dict) -> list[str]:
        folder = _measured_copy(tmp)
        if file == "descent_profile.csv":
            shutil.copy(CORPUS / file, folder / file)
        rows = _csv_rows(folder / file)
        mutate(rows)
        _write_rows(folder / file, rows)
        shared["flag"] = flag
        return ["measured", "check", str(folder), "--json", str(tmp / "findings.json")]

    return Item(f"measured-flag-{name}", "measured flag", build, "ok", flag)


def _set_col(column: str, value: str, row: int = 0) -> Callable[[list[list[str]]], None]:
    def mutate(rows: list[list[str]]) -> None:
        rows[1 + row][rows[0].index(column)] = value

    return mutate


def measured_items() -> list[Item]:
    items = []
    for file, column in _measured_numeric_columns():
        for label, value in (
            ("zero", "0"),
            ("neg", "-1"),
            ("huge", "1e300"),
            ("text", "abc"),
            ("empty", ""),
            ("nan", "nan"),
        ):
            items.append(_cell_item(file, column, 0, label, value, "measured"))
        for label, value in (("zero", "0"), ("huge", "1e300")):
            items.append(_cell_item(file, column, 0, label, value, "correlations"))
    # the command of _cell_item "measured" is a group: give it the check subcommand
    items = [
        Item(
            it.id,
            it.cls,
            (lambda b: lambda tmp, sh: _as_check(b(tmp, sh)))(it.build),
            it.expect,
        )
        if it.id.startswith("measured-measured-")
        else it
        for it in items
    ]
    items += [
        _folder_item("no-materials", lambda f: (f / "materials.csv").unlink(), "materials.csv"),
        _folder_item(
            "unit-inch",
            lambda f: _rename_header(
                f / "tube_discharge.csv", "orifice_diameter_m", "orifice_diameter_in"
            ),
            "allowed",
        ),
        _folder_item("empty-materials", lambda f: (f / "materials.csv").write_text("")),
        _folder_item(
            "latin1-materials",
            lambda f: (f / "materials.csv").write_bytes(b"material,d50_m\ncaf\xe9,0.01\n"),
        ),
        _folder_item(
            "two-units",
            lambda f: _add_column(f / "tube_discharge.csv", "orifice_diameter_mm", "80"),
            "several columns",
        ),
        Item(
            "measured-not-a-folder",
            "measured folder",
            lambda tmp, shared: ["measured", "check", str(_a_file(tmp))],
        ),
        Item(
            "measured-json-unwritable",
            "measured folder",
            lambda tmp, shared: [
                "measured",
                "check",
                str(MEASURED),
                "--json",
                str(_a_file(tmp) / "x.json"),
            ],
            phrase="--json",
        ),
        _flag_item(
            "kelvin-in-celsius",
            "tube_pressure_drop.csv",
            lambda rows: _kelvin_as_celsius(rows),
            "Kelvin value in a Celsius column",
        ),
        _flag_item(
            "orifice-larger-than-tube",
            "tube_discharge.csv",
            _set_col("orifice_diameter_m", "0.400"),
            "not smaller than the container",
        ),
        _flag_item(
            "upward-descent",
            "descent_profile.csv",
            _set_col("v_mm_s", "-4.0", row=1),
            "upward descent velocity",
        ),
        _flag_item(
            "zero-mass-flow",
            "tube_discharge.csv",
            _set_col("mass_flow_kg_s", "0"),
            "mass_flow_kg_s = 0 is not positive",
        ),
        _flag_item(
            "zero-container",
            "tube_discharge.csv",
            _set_col("container_diameter_m", "0"),
            "not positive",
        ),
        _flag_item(
            "astronomical-dp",
            "tube_pressure_drop.csv",
            _set_col("dp_per_m_Pa_m", "1e300"),
            "possible pressure_gradient range",
        ),
    ]
    return items


def _as_check(args: list[str]) -> list[str]:
    return ["measured", "check", *args[1:]]


def _rename_header(path: Path, old: str, new: str) -> None:
    rows = _csv_rows(path)
    rows[0][rows[0].index(old)] = new
    _write_rows(path, rows)


def _add_column(path: Path, name: str, value: str) -> None:
    rows = _csv_rows(path)
    rows[0].append(name)
    for r in rows[1:]:
        r.append(value)
    _write_rows(path, rows)


def _kelvin_as_celsius(rows: list[list[str]]) -> None:
    j = rows[0].index("gas_temperature_K")
    rows[0][j] = "gas_temperature_C"
    for r in rows[1:]:
        r[j] = str(float(r[j]))  # the Kelvin numbers, now read as degC


# --------------------------------------------------------------------------------------------
# Sweep specs
# --------------------------------------------------------------------------------------------


def _spec_text(name: str) -> str:
    return (SPECS / f"{name}.toml").read_text(encoding="utf-8")


def _spec_item(
    name: str, base: str, edit: Callable[[str], str], expect: str = "error", phrase: str = ""
) -> Item:
    def build(tmp: Path, shared: dict) -> list[str]:
        f = tmp / "spec.toml"
        f.write_text(edit(_spec_text(base)), encoding="utf-8")
        return [
            "dataset",
            "generate",
            str(f),
            "--out",
            str(tmp / "d.h5"),
            "--workers",
            "0",
            "--no-progress",
        ]

    return Item(f"spec-{name}", "spec", build, expect, phrase)


def _top(key: str, value: str) -> Callable[[str], str]:
    """Replace (or add) a top-level ``key = ...`` line of a spec."""

    def edit(text: str) -> str:
        lines = text.splitlines()
        for i, line in enumerate(lines):
            if line.startswith(f"{key} ="):
                lines[i] = f"{key} = {value}"
                return "\n".join(lines) + "\n"
        first_table = next(i for i, ln in enumerate(lines) if ln.startswith("["))
        lines.insert(first_table, f"{key} = {value}")
        return "\n".join(lines) + "\n"

    return edit


def _append(extra: str) -> Callable[[str], str]:
    return lambda text: text + "\n" + extra + "\n"


def spec_items() -> list[Item]:
    cf = "closed_form"
    items = [
        _spec_item("fixed-3", cf, _top("fixed", "3"), phrase="[fixed] must be a table"),
        _spec_item("samples-1e8", cf, _top("samples", "100000000"), phrase="[limits] samples"),
        _spec_item("samples-0", cf, _top("samples", "0")),
        _spec_item("samples-neg", cf, _top("samples", "-4")),
        _spec_item("samples-float", cf, _top("samples", "16.5")),
        _spec_item("samples-text", cf, _top("samples", '"many"')),
        _spec_item("seed-neg", cf, _top("seed", "-1")),
        _spec_item("solver-unknown", cf, _top("solver", '"magic"')),
        _spec_item("sampler-unknown", cf, _top("sampler", '"random"')),
        _spec_item("case-missing-file", cf, _top("case", '"nope.toml"')),
        _spec_item("material-unknown", cf, _top("material", '"unobtainium"')),
        _spec_item("unknown-key", cf, _top("bogus", "1")),
        _spec_item("limits-text", cf, _append('[limits]\nsamples = "lots"')),
        _spec_item("limits-unknown", cf, _append("[limits]\ncores = 3")),
        _spec_item("numerics-not-table", cf, _top("numerics", "3")),
        _spec_item(
            "beverloo-c-neg", cf, _append("[numerics]\nbeverloo_c = -0.5"), phrase="Beverloo"
        ),
        _spec_item(
            "beverloo-k-huge", cf, _append("[numerics]\nbeverloo_k = 1e9"), phrase="Beverloo"
        ),
        _spec_item("beverloo-c-nan", cf, _append("[numerics]\nbeverloo_c = nan")),
        _spec_item("numerics-unknown", cf, _append("[numerics]\nmesh = 3")),
        _spec_item("fixed-unknown", cf, _append("[fixed]\nmagic_m = 1.0")),
        _spec_item("fixed-nan", cf, _append("[fixed]\ngas_temperature_K = nan")),
        _spec_item("fixed-text", cf, _append('[fixed]\ngas_temperature_K = "hot"')),
        _spec_item("fixed-and-varied", cf, _append("[fixed]\ngas_flow_m3_s = 0.01"), phrase="both"),
        _spec_item(
            "range-reversed",
            cf,
            lambda t: t.replace("range = [0.0, 0.12]", "range = [0.12, 0.0]"),
        ),
        _spec_item(
            "range-inf", cf, lambda t: t.replace("range = [0.0, 0.12]", "range = [0.0, inf]")
        ),
        _spec_item(
            "range-three",
            cf,
            lambda t: t.replace("range = [0.0, 0.12]", "range = [0.0, 0.1, 0.12]"),
        ),
        _spec_item(
            "log-range-zero",
            cf,
            lambda t: t.replace("range = [0.0, 0.12]", "log_range = [0.0, 0.12]"),
        ),
        _spec_item(
            "opening-below-arching",
            cf,
            lambda t: t.replace("range = [0.085, 0.14]", "range = [0.01, 0.14]"),
            phrase="sample",
        ),
        _spec_item(
            "grid-1000-cubed",
            cf,
            lambda t: (
                _top("sampler", '"grid"')(_top("samples", "1")(t))
                .replace("samples = 1\n", "")
                .replace("range = [0.085, 0.14]", "range = [0.085, 0.14]\npoints = 1000")
                .replace("range = [0.0, 0.12]", "range = [0.0, 0.12]\npoints = 1000")
                + "[parameters.gas_temperature_K]\nrange = [280.0, 300.0]\npoints = 1000\n"
            ),
            phrase="cap",
        ),
        _spec_item(
            "kinematic-2e6-cells",
            "kinematic",
            lambda t: t.replace("nx = 13", "nx = 2000000"),
            phrase="profile_points",
        ),
        _spec_item(
            "kinematic-b-zero", "kinematic", lambda t: t + "b_over_d = 0.0\n", phrase="B / d"
        ),
        _spec_item("parameters-empty", cf, lambda t: t.split("[parameters")[0]),
        _spec_item("toml-syntax", cf, lambda t: t + "\n[parameters\n"),
        _spec_item("valid", cf, lambda t: t, expect="ok"),
        _spec_item(
            "valid-limits-lifted",
            cf,
            _append("[limits]\nsamples = 200000"),
            expect="ok",
        ),
        Item(
            "spec-latin1",
            "spec",
            lambda tmp, shared: [
                "dataset",
                "generate",
                str(CORPUS / "spec_latin1.toml"),
                "--out",
                str(tmp / "d.h5"),
                "--workers",
                "0",
            ],
            phrase="UTF-8",
        ),
        Item(
            "spec-missing",
            "spec",
            lambda tmp, shared: [
                "dataset",
                "generate",
                str(tmp / "no.toml"),
                "--out",
                str(tmp / "d.h5"),
            ],
            phrase="does not exist",
        ),
        Item(
            "spec-out-under-file",
            "spec",
            lambda tmp, shared: [
                "dataset",
                "generate",
                str(SPECS / "closed_form.toml"),
                "--out",
                str(_a_file(tmp) / "d.h5"),
                "--workers",
                "0",
            ],
            phrase="--out",
        ),
        Item(
            "spec-scheduler-malformed",
            "CLI option",
            lambda tmp, shared: [
                "dataset",
                "generate",
                str(SPECS / "closed_form.toml"),
                "--out",
                str(tmp / "d.h5"),
                "--scheduler",
                "not a url:::",
                "--no-progress",
            ],
            phrase="--scheduler",
        ),
    ]
    return items


# --------------------------------------------------------------------------------------------
# Tampered datasets and models
# --------------------------------------------------------------------------------------------


def _copy_dataset(tmp: Path, shared: dict) -> Path:
    dst = tmp / "d.h5"
    shutil.copy(shared["dataset"], dst)
    return dst


def _h5_item(name: str, tamper: Callable[[h5py.File], None], cmd: str = "info") -> Item:
    def build(tmp: Path, shared: dict) -> list[str]:
        f = _copy_dataset(tmp, shared)
        with h5py.File(f, "r+") as h:
            tamper(h)
        if cmd == "info":
            return ["dataset", "info", str(f)]
        if cmd == "train":
            return [
                "train",
                str(f),
                "--out",
                str(tmp / "m"),
                "--members",
                "2",
                "--max-epochs",
                "10",
            ]
        return [
            "dataset",
            "generate",
            str(SPECS / "closed_form.toml"),
            "--out",
            str(f),
            "--workers",
            "0",
            "--no-progress",
        ]

    return Item(f"dataset-{cmd}-{name}", "tampered dataset", build)


def _flip_output_byte(h: h5py.File) -> None:
    d = h["outputs/discharge_m3_s"]
    offset = d.id.get_offset()
    h.flush()
    path = h.filename
    h.close()
    with open(path, "r+b") as fh:
        fh.seek(offset + 3)
        b = fh.read(1)
        fh.seek(offset + 3)
        fh.write(bytes([b[0] ^ 0x10]))


def _replace(path: str, data: object) -> Callable[[h5py.File], None]:
    def tamper(h: h5py.File) -> None:
        del h[path]
        h[path] = data

    return tamper


def dataset_items() -> list[Item]:
    tampers: dict[str, Callable[[h5py.File], None]] = {
        "missing-outputs": lambda h: h.__delitem__("outputs"),
        "missing-samples": lambda h: h.__delitem__("samples"),
        "missing-status": lambda h: h.__delitem__("samples/status"),
        "missing-input": lambda h: h.__delitem__("inputs/gas_flow_m3_s"),
        "schema-version-text": lambda h: h.attrs.__setitem__("schema_version", "one"),
        "schema-version-2": lambda h: h.attrs.__setitem__("schema_version", 2),
        "schema-missing": lambda h: h.attrs.__delitem__("schema"),
        "order-not-json": lambda h: h["inputs"].attrs.__setitem__("order", "[not json"),
        "order-wrong-type": lambda h: h["inputs"].attrs.__setitem__("order", "3"),
        "n-samples-text": lambda h: h.attrs.__setitem__("n_samples", "many"),
        "short-output": _replace("outputs/discharge_m3_s", np.zeros(3)),
        "short-status": _replace("samples/status", np.ones(3, dtype=np.int8)),
        "status-7": _replace("samples/status", np.full(16, 7, dtype=np.int8)),
        "text-output": _replace("outputs/discharge_m3_s", np.array(["a"] * 16, dtype="S1")),
        "edited-output": lambda h: h["outputs/discharge_m3_s"].__setitem__(0, 1.0),
        "edited-attr": lambda h: h.attrs.__setitem__("spec_name", "other"),
        "bit-flip": _flip_output_byte,
        "checksum-removed": lambda h: h["outputs/discharge_m3_s"].attrs.__delitem__("sha256"),
    }
    items = [_h5_item(name, t) for name, t in tampers.items()]
    for name in ("missing-outputs", "short-output", "bit-flip", "edited-output"):
        items.append(_h5_item(name, tampers[name], "train"))
        items.append(_h5_item(name, tampers[name], "resume"))
    items += [
        Item(
            "dataset-info-garbage",
            "tampered dataset",
            lambda tmp, shared: ["dataset", "info", str(CORPUS / "not_a_dataset.h5")],
        ),
        Item(
            "dataset-info-empty",
            "tampered dataset",
            lambda tmp, shared: ["dataset", "info", str(_empty(tmp / "e.h5"))],
        ),
        Item(
            "dataset-info-missing",
            "tampered dataset",
            lambda tmp, shared: ["dataset", "info", str(tmp / "none.h5")],
            phrase="does not exist",
        ),
        Item(
            "dataset-info-valid",
            "tampered dataset",
            lambda tmp, shared: ["dataset", "info", str(shared["dataset"])],
            expect="ok",
        ),
        Item(
            "train-out-under-file",
            "CLI option",
            lambda tmp, shared: [
                "train",
                str(shared["dataset"]),
                "--out",
                str(_a_file(tmp) / "m"),
            ],
            phrase="--out",
        ),
    ]
    return items


def _empty(path: Path) -> Path:
    path.write_bytes(b"")
    return path


def _model_item(name: str, tamper: Callable[[Path], None], phrase: str = "") -> Item:
    def build(tmp: Path, shared: dict) -> list[str]:
        m = tmp / "model"
        shutil.copytree(shared["model"], m)
        tamper(m)
        return [
            "optimise",
            "--model",
            str(m),
            "--objective",
            "throughput",
            "--trials",
            "2",
            "--rounds",
            "1",
            "--out",
            str(tmp / "opt"),
        ]

    return Item(f"model-{name}", "tampered model", build, "error", phrase)


def _edit_json(edit: Callable[[dict], None]) -> Callable[[Path], None]:
    def tamper(m: Path) -> None:
        doc = json.loads((m / "model.json").read_text(encoding="utf-8"))
        edit(doc)
        (m / "model.json").write_text(json.dumps(doc), encoding="utf-8")

    return tamper


def _first_output(doc: dict) -> dict:
    return next(iter(doc["outputs"].values()))


def _nan_weights(m: Path) -> None:
    import torch

    t = torch.load(m / "weights.pt", weights_only=True)
    k = next(k for k in t if "member0" in k and "weight" in k)
    t[k] = t[k] * float("nan")
    torch.save(t, m / "weights.pt")


def _wrong_shape_weights(m: Path) -> None:
    import torch

    t = torch.load(m / "weights.pt", weights_only=True)
    k = next(k for k in t if "member0" in k and "weight" in k)
    t[k] = torch.zeros(3, 3)
    torch.save(t, m / "weights.pt")


def _pickled_object(m: Path) -> None:
    import pickle

    (m / "weights.pt").write_bytes(pickle.dumps(Item))  # a class: refused by weights_only


def model_items() -> list[Item]:
    def drop(key: str) -> Callable[[Path], None]:
        return _edit_json(lambda d: d.pop(key))

    items = [
        _model_item("json-garbage", lambda m: (m / "model.json").write_text("{not json"), "JSON"),
        _model_item(
            "json-truncated",
            lambda m: (m / "model.json").write_text((m / "model.json").read_text()[:200]),
            "JSON",
        ),
        _model_item("json-list", lambda m: (m / "model.json").write_text("[1, 2]")),
        _model_item("json-latin1", lambda m: (m / "model.json").write_bytes(b'{"a": "\xe9"}')),
        _model_item("missing-config", drop("config"), "config"),
        _model_item("missing-inputs", drop("inputs"), "inputs"),
        _model_item("missing-outputs", drop("outputs"), "outputs"),
        _model_item("missing-format", drop("format"), "format"),
        _model_item("config-width-text", _edit_json(lambda d: d["config"].update(width="wide"))),
        _model_item(
            "config-width-wrong", _edit_json(lambda d: d["config"].update(width=7)), "member"
        ),
        _model_item(
            "config-depth-wrong", _edit_json(lambda d: d["config"].update(depth=4)), "member"
        ),
        _model_item("members-1", _edit_json(lambda d: _first_output(d).update(members=1))),
        _model_item("members-9", _edit_json(lambda d: _first_output(d).update(members=9))),
        _model_item("n-targets-5", _edit_json(lambda d: _first_output(d).update(n_targets=5))),
        _model_item("q-nan", _edit_json(lambda d: _first_output(d).update(q=float("nan")))),
        _model_item("q-negative", _edit_json(lambda d: _first_output(d).update(q=-1.0))),
        _model_item("shape-bad", _edit_json(lambda d: _first_output(d).update(shape=[4]))),
        _model_item("design-bad", _edit_json(lambda d: _first_output(d).update(design="magic"))),
        _model_item(
            "bounds-reversed",
            _edit_json(
                lambda d: d["inputs"].update(low=d["inputs"]["high"], high=d["inputs"]["low"])
            ),
        ),
        _model_item("bounds-short", _edit_json(lambda d: d["inputs"].update(low=[0.0]))),
        _model_item(
            "bounds-nan",
            _edit_json(lambda d: d["inputs"].update(low=[float("nan")] * len(d["inputs"]["low"]))),
        ),
        _model_item("weights-empty", lambda m: (m / "weights.pt").write_bytes(b""), "empty"),
        _model_item("weights-missing", lambda m: (m / "weights.pt").unlink(), "weights.pt"),
        _model_item("weights-garbage", lambda m: (m / "weights.pt").write_bytes(b"\x00" * 64)),
        _model_item("weights-nan", _nan_weights, "non-finite"),
        _model_item("weights-wrong-shape", _wrong_shape_weights, "member"),
        _model_item("weights-pickled-class", _pickled_object),
        _model_item("model-json-missing", lambda m: (m / "model.json").unlink(), "model.json"),
        _model_item("folder-empty", lambda m: [p.unlink() for p in m.iterdir()]),
        Item(
            "model-missing-folder",
            "tampered model",
            lambda tmp, shared: ["check", "--model", str(tmp / "none"), "--n", "2"],
        ),
    ]
    return items


# --------------------------------------------------------------------------------------------
# Optimiser requests and other options
# --------------------------------------------------------------------------------------------


def _opt(*extra: str, expect: str = "error", phrase: str = "", name: str) -> Item:
    def build(tmp: Path, shared: dict) -> list[str]:
        return [
            "optimise",
            "--model",
            str(shared["model"]),
            "--trials",
            "2",
            "--rounds",
            "1",
            "--out",
            str(tmp / "opt"),
            *[a.replace("{file}", str(_a_file(tmp))) for a in extra],
        ]

    return Item(f"optimise-{name}", "CLI option", build, expect, phrase)


def option_items() -> list[Item]:
    return [
        _opt("--objective", "throughput", "--target-throughput-dm3-s", "-3", name="target-neg"),
        _opt("--objective", "throughput", "--target-throughput-dm3-s", "0", name="target-zero"),
        _opt("--objective", "throughput", "--target-throughput-dm3-s", "nan", name="target-nan"),
        _opt("--objective", "throughput", "--dp-max-pa", "-1", name="dp-neg"),
        _opt(
            "--objective",
            "throughput",
            "--fix",
            "gas_flow_m3_s=5.0",
            name="fix-outside-box",
            phrase="training box",
        ),
        _opt("--objective", "throughput", "--fix", "gas_flow_m3_s", name="fix-no-value"),
        _opt("--objective", "throughput", "--fix", "gas_flow_m3_s=abc", name="fix-text"),
        _opt("--objective", "throughput", "--fix", "magic=1", name="fix-unknown"),
        _opt("--objective", "throughput", "--vary", "magic", name="vary-unknown"),
        _opt("--objective", "uniformity", name="no-profile-output"),
        _opt("--objective", "rtd_cv", name="no-rtd-output"),
        _opt("--objective", "bogus", name="objective-bogus"),
        _opt("--objective", "throughput", "--storage", "bogus://nowhere", name="storage-bogus"),
        _opt("--objective", "throughput", "--storage", "not a url", name="storage-garbage"),
        _opt("--objective", "throughput", "--trials", "0", name="trials-zero"),
        _opt(
            "--objective",
            "throughput",
            "--out",
            "{file}/sub",
            name="out-under-file",
        ),
        _opt("--objective", "throughput", expect="ok", name="valid"),
        Item(
            "cli-unknown-command",
            "CLI option",
            lambda tmp, shared: ["frobnicate"],
        ),
        Item("cli-unknown-option", "CLI option", lambda tmp, shared: ["case", "show", "--bogus"]),
        Item(
            "train-members-1",
            "CLI option",
            lambda tmp, shared: [
                "train",
                str(shared["dataset"]),
                "--out",
                str(tmp / "m"),
                "--members",
                "1",
            ],
        ),
        Item(
            "train-unknown-output",
            "CLI option",
            lambda tmp, shared: [
                "train",
                str(shared["dataset"]),
                "--out",
                str(tmp / "m"),
                "--output",
                "magic",
                "--members",
                "2",
                "--max-epochs",
                "10",
            ],
        ),
        Item(
            "check-json-into-folder",
            "CLI option",
            lambda tmp, shared: ["check", "--model", str(shared["model"]), "--json", str(tmp)],
            phrase="is a directory",
        ),
        Item(
            "correlations-json-unwritable",
            "CLI option",
            lambda tmp, shared: [
                "correlations",
                str(MEASURED),
                "--json",
                "/proc/shaftrom-cannot-write/x.json",
            ],
            phrase="--json",
        ),
    ]


def _cmd(name: str, *args: str, phrase: str = "") -> Item:
    """A command of another group that must refuse its input before any solve: ``{tmp}``
    is the work folder, ``{file}`` a plain file (a path under it cannot be written),
    ``{latin1}`` the Latin-1 case, ``{model}``/``{dataset}`` the shared ones."""

    def build(tmp: Path, shared: dict) -> list[str]:
        subs = {
            "{tmp}": str(tmp),
            "{file}": str(_a_file(tmp)),
            "{latin1}": str(CORPUS / "case_latin1.toml"),
            "{model}": str(shared["model"]),
            "{dataset}": str(shared["dataset"]),
        }
        out = []
        for a in args:
            for k, v in subs.items():
                a = a.replace(k, v)
            out.append(a)
        return out

    return Item(f"cli-{name}", "CLI option", build, "error", phrase)


def group_items() -> list[Item]:
    """Every command group goes through the one error path."""
    return [
        _cmd("fem-out-under-file", "fem", "solve", "--out", "{file}/x", phrase="--out"),
        _cmd("fem-material", "fem", "solve", "--material", "unobtainium", "--out", "{tmp}/o"),
        _cmd("fem-opening-neg", "fem", "solve", "--opening", "-1", "--out", "{tmp}/o"),
        _cmd("fem-case-latin1", "fem", "solve", "--case", "{latin1}", "--out", "{tmp}/o"),
        _cmd("fem-mesh-too-fine", "fem", "solve", "--mesh-size", "0.001", "--out", "{tmp}/o"),
        _cmd(
            "fem-over-dof-cap",
            "fem",
            "solve",
            "--mesh-size",
            "0.01",
            "--max-dofs",
            "1000",
            "--out",
            "{tmp}/o",
            phrase="--max-dofs",
        ),
        _cmd(
            "dem-tube-material",
            "dem",
            "tube",
            "--material",
            "x",
            "--orifice",
            "0.1",
            "--json",
            "{tmp}/t.json",
        ),
        _cmd(
            "dem-tube-json-under-file",
            "dem",
            "tube",
            "--material",
            "wood_12",
            "--orifice",
            "0.1",
            "--json",
            "{file}/x.json",
            phrase="--json",
        ),
        _cmd("dem-shaft-case-latin1", "dem", "shaft", "--case", "{latin1}", "--out", "{tmp}/o"),
        _cmd("dem-bench-json-under-file", "dem", "bench", "slab_silo", "--json", "{file}/x.json"),
        _cmd(
            "coupling-tube-material",
            "coupling",
            "tube",
            "--material",
            "x",
            "--json",
            "{tmp}/c.json",
        ),
        _cmd(
            "coupling-discharge-json-under-file",
            "coupling",
            "discharge",
            "--material",
            "wood_12",
            "--orifice-mm",
            "100",
            "--json",
            "{file}/x.json",
            phrase="--json",
        ),
        _cmd("compare-case-latin1", "compare", "--case", "{latin1}", "--out", "{tmp}/o"),
        _cmd("compare-out-under-file", "compare", "--out", "{file}/x", phrase="--out"),
        _cmd(
            "train-mf-missing-low",
            "train-mf",
            "--low",
            "{tmp}/no",
            "--high",
            "{dataset}",
            "--out",
            "{tmp}/m",
        ),
        _cmd(
            "train-mf-out-under-file",
            "train-mf",
            "--low",
            "{model}",
            "--high",
            "{dataset}",
            "--out",
            "{file}/m",
        ),
        _cmd("loop-folder-is-file", "loop", "{file}", "--out", "{tmp}/o"),
        _cmd("loop-out-under-file", "loop", str(MEASURED), "--out", "{file}/x", phrase="--out"),
        _cmd("loop-missing-folder", "loop", "{tmp}/none", "--out", "{tmp}/o"),
        _cmd(
            "train-missing-dataset",
            "train",
            "{tmp}/none.h5",
            "--out",
            "{tmp}/m",
            phrase="does not exist",
        ),
        _cmd("info-on-folder", "dataset", "info", "{tmp}"),
        _cmd(
            "demo-case-latin1", "demo", "--case", "{latin1}", "--out", "{tmp}/runs", phrase="UTF-8"
        ),
        _cmd("demo-out-under-file", "demo", "--out", "{file}/runs", phrase="--out"),
        _cmd("check-model-is-dataset", "check", "--model", "{dataset}", "--n", "2"),
    ]


ITEMS = (
    group_items()
    + case_items()
    + measured_items()
    + spec_items()
    + dataset_items()
    + model_items()
    + option_items()
)


# --------------------------------------------------------------------------------------------
# The replay
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def shared(tmp_path_factory) -> dict:
    """A tiny closed-form dataset and a tiny surrogate trained on it (seconds)."""
    from rom.provenance import file_sha256
    from rom.surrogate import TrainConfig, train
    from rom.sweeps import runner
    from rom.sweeps.spec import load_spec

    base = tmp_path_factory.mktemp("corpus")
    ds_path = base / "d.h5"
    ds = runner.generate(
        load_spec(SPECS / "closed_form.toml"),
        ds_path,
        workers=0,
        progress=False,
        log=lambda m: None,
    )
    cfg = TrainConfig(
        members=2, width=8, depth=1, max_epochs=10, lbfgs_steps=1, patience=1, cv_folds=2
    )
    model = train(ds, config=cfg, design="direct", dataset_hash=file_sha256(ds_path))
    model.save(base / "model")
    return {"dataset": ds_path, "model": base / "model"}


class _Timeout(Exception):
    pass


def _alarm(signum: int, frame: object) -> None:
    raise _Timeout


def replay(item: Item, tmp: Path, shared: dict) -> tuple[int, str, str, float]:
    """Run one item in-process; return exit status, stdout, stderr and wall time."""
    from rom.cli.main import cli

    args = item.build(tmp, shared)
    runner = CliRunner()
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, ITEM_LIMIT_S)
    t0 = time.perf_counter()
    try:
        res = runner.invoke(cli, args, catch_exceptions=True)
    except _Timeout:
        pytest.fail(f"{item.id}: no result within {ITEM_LIMIT_S:g} s (a hang)")
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    wall = time.perf_counter() - t0
    if res.exception is not None and not isinstance(res.exception, SystemExit):
        import traceback

        tb = "".join(traceback.format_exception(res.exception))
        pytest.fail(f"{item.id}: traceback ({args})\n{tb}")
    return res.exit_code, res.stdout, res.stderr, wall


def check_outcome(item: Item, code: int, out: str, err: str) -> None:
    """The contract of the corpus (see the module docstring)."""
    assert "Traceback" not in out + err, f"{item.id}: traceback in the output"
    if code == 2:
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1, f"{item.id}: {len(lines)} lines on stderr: {err!r}"
        assert lines[0].startswith("shaftrom: error:"), f"{item.id}: {lines[0]!r}"
        assert item.expect in ("error", "either"), f"{item.id}: refused: {lines[0]}"
        if item.phrase:
            assert item.phrase in lines[0], f"{item.id}: {item.phrase!r} not in {lines[0]!r}"
    else:
        assert code == 0, f"{item.id}: exit {code}: {err!r}"
        assert item.expect in ("ok", "either"), f"{item.id}: accepted: {out[-300:]!r}"


#: Mutated measured cells that ``measured check`` may accept without a new warning: empty
#: optional values, zeros that are real values (no gas, a frictionless or non-rolling contact,
#: a zero spread), and a column the reader keeps as an extra without interpreting it.
ACCEPTED_WITHOUT_FINDING = {
    "dem_contact_parameters.csv:friction_coefficient[0]=zero",
    "dem_contact_parameters.csv:rolling_resistance_m[0]=zero",
    "materials.csv:sphericity[0]=empty",
    "materials.csv:particle_density_kg_m3[0]=empty",
    "materials.csv:bulk_density_kg_m3[0]=empty",
    "materials.csv:bulk_porosity[0]=empty",
    "shaft_descent_summary.csv:slide_opening_m[0]=empty",
    "shaft_descent_summary.csv:value[0]=zero",
    "tube_discharge.csv:gas_flow_m3_h[0]=zero",
    "tube_discharge.csv:gas_flow_m3_h[0]=empty",
    "tube_discharge.csv:air_velocity_in_bulk_m_s[0]=zero",
    "tube_discharge.csv:air_velocity_in_bulk_m_s[0]=neg",
    "tube_discharge.csv:air_velocity_in_bulk_m_s[0]=empty",
    "tube_discharge.csv:descent_rate_m_s[0]=empty",
    "tube_pressure_drop.csv:dp_std_reported[0]=zero",
    "tube_pressure_drop.csv:dp_std_reported[0]=empty",
    "tube_pressure_drop.csv:n_repeats[0]=empty",
    *(
        f"tube_pressure_drop.csv:gas_flow_std_reported[0]={label}"
        for label in ("zero", "neg", "huge", "text", "empty", "nan")
    ),
}


def _baseline_warnings() -> set[tuple[str, str, str, str]]:
    from rom.measured.reader import load_measured

    data = load_measured(MEASURED)
    return {(f.kind, f.file, f.where, f.message) for f in data.warnings()}


@pytest.mark.parametrize("item", ITEMS, ids=[it.id for it in ITEMS])
def test_corpus_item(item: Item, tmp_path: Path, shared: dict) -> None:
    code, out, err, _ = replay(item, tmp_path, shared)
    check_outcome(item, code, out, err)
    if item.id.startswith("measured-measured-") and code == 0:
        # accepted: the mutated cell is reported as a warning, unless it is a valid value
        doc = json.loads((tmp_path / "out.json").read_text(encoding="utf-8"))
        base = _baseline_warnings()
        new = [
            f
            for f in doc["findings"]
            if f["severity"] == "warning"
            and (f["kind"], f["file"], f["where"], f["message"]) not in base
        ]
        cell = item.id.removeprefix("measured-measured-")
        assert new or cell in ACCEPTED_WITHOUT_FINDING, f"{item.id}: accepted silently"
    if item.cls == "measured flag":
        # accepted, and the finding that flags the row is in the JSON the command wrote
        findings = json.loads((tmp_path / "findings.json").read_text(encoding="utf-8"))
        messages = [f["message"] for f in findings["findings"] if f["severity"] == "warning"]
        assert any(item.phrase in m for m in messages), f"{item.id}: not flagged: {messages}"


def test_corpus_size_and_classes() -> None:
    """The corpus covers every class with hundreds of items (counted in the validation doc)."""
    classes = {it.cls for it in ITEMS}
    assert classes >= {
        "case file",
        "measured folder",
        "measured flag",
        "spec",
        "tampered dataset",
        "tampered model",
        "CLI option",
    }
    assert len(ITEMS) >= 300
    assert len({it.id for it in ITEMS}) == len(ITEMS)


# --------------------------------------------------------------------------------------------
# Process-level items, concurrency and false positives
# --------------------------------------------------------------------------------------------

_ENTRY = "from rom.cli import main; raise SystemExit(main())"


@pytest.mark.parametrize(
    ("args", "code"),
    [
        (["case", "show", str(CORPUS / "case_latin1.toml")], 2),
        (["measured", "check", "--bogus"], 2),
        (["case", "show"], 0),
    ],
    ids=["latin1-case", "bad-option", "valid"],
)
def test_real_process(args: list[str], code: int) -> None:
    """A few items as real processes: the exit status and one line on stderr, no traceback."""
    res = subprocess.run(
        [sys.executable, "-c", _ENTRY, *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
    )
    assert res.returncode == code, res.stderr
    assert "Traceback" not in res.stderr
    if code == 2:
        assert len(res.stderr.strip().splitlines()) == 1
        assert res.stderr.startswith("shaftrom: error:")


def test_second_writer_is_refused_and_live_temporaries_kept(tmp_path: Path, shared: dict) -> None:
    """Two writers of one dataset: the second is refused at once; a live writer's temporary
    file is not deleted, a dead one's is."""
    from rom.cli.main import cli
    from rom.sweeps.store import remove_stale_temporaries, writer_lock

    target = tmp_path / "d.h5"
    live = tmp_path / f".d.h5.{_live_pid()}.tmp"
    live.write_bytes(b"in progress")
    dead = tmp_path / f".d.h5.{_dead_pid()}.tmp"
    dead.write_bytes(b"left by a kill")
    remove_stale_temporaries(target)
    assert live.exists() and not dead.exists()
    args = ["dataset", "generate", str(SPECS / "closed_form.toml"), "--out", str(target)]
    with writer_lock(target):
        res = CliRunner().invoke(cli, [*args, "--workers", "0", "--no-progress"])
    assert res.exit_code == 2 and "being written by another process" in res.stderr
    res = CliRunner().invoke(cli, [*args, "--workers", "0", "--no-progress"])
    assert res.exit_code == 0, res.stderr
    assert live.exists()


def _live_pid() -> int:
    return 1  # init: always alive


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_integrity_check_has_no_false_positives(tmp_path: Path, shared: dict) -> None:
    """Checksums: an untouched file and a re-committed copy load; every single-byte change of
    the output data is caught (32 positions)."""
    from rom.sweeps.store import StoreError, commit, load_dataset

    ds = load_dataset(shared["dataset"])
    commit(ds, tmp_path / "again.h5")
    again = load_dataset(tmp_path / "again.h5")
    np.testing.assert_array_equal(again.outputs["discharge_m3_s"], ds.outputs["discharge_m3_s"])
    with h5py.File(shared["dataset"], "r") as h:
        offset = h["outputs/discharge_m3_s"].id.get_offset()
        nbytes = h["outputs/discharge_m3_s"].id.get_storage_size()
    caught = 0
    positions = np.linspace(0, nbytes - 1, 32).astype(int)
    for k in positions:
        f = tmp_path / f"flip{k}.h5"
        shutil.copy(shared["dataset"], f)
        with open(f, "r+b") as fh:
            fh.seek(offset + int(k))
            b = fh.read(1)
            fh.seek(offset + int(k))
            fh.write(bytes([b[0] ^ 0x01]))
        with pytest.raises(StoreError, match="checksum"):
            load_dataset(f)
        caught += 1
    assert caught == len(positions)


def test_rejected_outputs_are_failed_samples() -> None:
    """Non-finite or negative outputs of non-negative quantities fail a sample; NaN outside a
    profile and negative values of signed quantities do not."""
    from rom.sweeps.runner import check_outputs

    assert check_outputs({"discharge_m3_s": np.array(3e-3)}) == ""
    assert "not finite" in check_outputs({"discharge_m3_s": np.array(np.inf)})
    assert "not finite" in check_outputs({"rtd_cv": np.array(np.nan)})
    assert "negative" in check_outputs({"discharge_m3_s": np.array(-1e-4)})
    assert "negative" in check_outputs({"dp_total_Pa": np.array(-5.0)})
    assert check_outputs({"profiles_m_s": np.array([[1.0, np.nan], [2.0, 0.5]])}) == ""
    assert "infinite" in check_outputs({"profiles_m_s": np.array([[1.0, np.inf]])})
    assert "NaN everywhere" in check_outputs({"profiles_m_s": np.full((2, 3), np.nan)})
    assert check_outputs({"tap_pressure_Pa": np.array(-3.0)}) == ""  # a gauge pressure: signed

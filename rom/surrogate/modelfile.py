"""Checked reading of a saved surrogate folder: structure, shapes and finiteness, by file and field.

A model folder is user input like any other (it may be truncated, edited or mixed from two
trainings), so :func:`read_model_folder` checks it completely before anything is built from it
and names the file and the field that are wrong. Weights are read with
``torch.load(weights_only=True)``: tensors only, no code runs from the file.
"""

from __future__ import annotations

import json
import math
import pickle
import warnings
from pathlib import Path
from typing import Any

import torch

from rom.errors import SurrogateError

#: Keys every model.json has.
REQUIRED_KEYS = ("format", "version", "inputs", "outputs", "config")
#: Keys of every output entry of model.json.
OUTPUT_KEYS = ("name", "shape", "unit", "design", "log", "members", "q", "n_targets")


def _fail(path: Path, what: str) -> SurrogateError:
    return SurrogateError(f"{path}: {what}")


def _int(path: Path, field: str, v: object, low: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < low:
        raise _fail(path, f"{field} = {v!r}: an integer >= {low} is needed")
    return v


def _finite(path: Path, field: str, v: object) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise _fail(path, f"{field} = {v!r}: a finite number is needed")
    return float(v)


def read_model_folder(
    folder: Path, fmt: str, version: int
) -> tuple[dict[str, Any], dict[str, torch.Tensor]]:
    """The checked ``model.json`` document and ``weights.pt`` tensors of a model folder.

    Raises
    ------
    SurrogateError
        Missing files, JSON that does not parse or lacks a field, an input box that is not
        finite or empty, output entries with bad members/shape/q, a weights file that is empty,
        not a tensor file, or holds non-finite values; the message names file and field.
    """
    doc_path, w_path = folder / "model.json", folder / "weights.pt"
    if not folder.is_dir():
        raise SurrogateError(f"{folder} is not a saved surrogate: the folder does not exist")
    for p in (doc_path, w_path):
        if not p.is_file():
            raise SurrogateError(f"{folder} is not a saved surrogate: {p.name} is missing")
    try:
        doc = json.loads(doc_path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise _fail(doc_path, f"not UTF-8 text ({exc.reason})") from exc
    except json.JSONDecodeError as exc:
        raise _fail(doc_path, f"not valid JSON ({exc.msg} at line {exc.lineno})") from exc
    if not isinstance(doc, dict):
        raise _fail(doc_path, "the document must be a JSON object")
    if doc.get("format") != fmt or doc.get("version") != version:
        raise _fail(
            doc_path,
            f"format {doc.get('format')} v{doc.get('version')} not readable ({fmt} v{version})",
        )
    missing = [k for k in REQUIRED_KEYS if k not in doc]
    if missing:
        raise _fail(doc_path, f"missing key(s) {', '.join(missing)}")
    _check_inputs(doc_path, doc["inputs"])
    cfg = doc["config"]
    if not isinstance(cfg, dict):
        raise _fail(doc_path, "config must be an object")
    for k in ("width", "depth"):
        _int(doc_path, f"config.{k}", cfg.get(k), 1)
    outs = doc["outputs"]
    if not isinstance(outs, dict) or not outs:
        raise _fail(doc_path, "outputs must be a non-empty object")
    for name, hm in outs.items():
        _check_output(doc_path, name, hm)
    if w_path.stat().st_size == 0:
        raise _fail(w_path, "the weights file is empty")
    try:
        with warnings.catch_warnings():
            # torch warns about pickle protocols of foreign files; the refusal below says it all
            warnings.simplefilter("ignore", UserWarning)
            tensors = torch.load(w_path, weights_only=True)
    except (pickle.UnpicklingError, EOFError, RuntimeError, ValueError, OSError) as exc:
        raise _fail(
            w_path,
            f"not a tensor file written by shaftrom ({type(exc).__name__}: it is damaged or "
            f"holds objects other than tensors, which are never loaded)",
        ) from exc
    if not isinstance(tensors, dict) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in tensors.items()
    ):
        raise _fail(w_path, "must map names to tensors")
    for k, v in tensors.items():
        if v.is_floating_point() and not bool(torch.isfinite(v).all()):
            raise _fail(w_path, f"tensor {k} holds non-finite values (NaN or inf)")
    return doc, tensors


def _check_inputs(path: Path, inputs: object) -> None:
    if not isinstance(inputs, dict):
        raise _fail(path, "inputs must be an object")
    for k in ("numeric", "low", "high", "categorical"):
        if not isinstance(inputs.get(k), list):
            raise _fail(path, f"inputs.{k} must be a list")
    num, low, high = inputs["numeric"], inputs["low"], inputs["high"]
    if not (len(num) == len(low) == len(high)):
        raise _fail(path, f"inputs: {len(num)} names, {len(low)} low and {len(high)} high bounds")
    for name, lo, hi in zip(num, low, high, strict=True):
        a = _finite(path, f"inputs.low of {name}", lo)
        b = _finite(path, f"inputs.high of {name}", hi)
        if b < a:
            raise _fail(path, f"inputs: {name} has high {b:g} below low {a:g}")
    for entry in inputs["categorical"]:
        if (
            not isinstance(entry, list)
            or len(entry) != 2
            or not isinstance(entry[0], str)
            or not isinstance(entry[1], list)
            or not entry[1]
        ):
            raise _fail(path, f"inputs.categorical entry {entry!r}: [name, [levels...]] needed")
    if not num and not inputs["categorical"]:
        raise _fail(path, "inputs: the model has no inputs")


def _check_output(path: Path, name: str, hm: object) -> None:
    where = f"outputs.{name}"
    if not isinstance(hm, dict):
        raise _fail(path, f"{where} must be an object")
    missing = [k for k in OUTPUT_KEYS if k not in hm]
    if missing:
        raise _fail(path, f"{where}: missing key(s) {', '.join(missing)}")
    _int(path, f"{where}.members", hm["members"], 2)
    _int(path, f"{where}.n_targets", hm["n_targets"], 1)
    q = _finite(path, f"{where}.q", hm["q"])
    if q < 0.0:
        raise _fail(path, f"{where}.q = {q:g}: the conformal quantile is not negative")
    shape = hm["shape"]
    if not isinstance(shape, list) or not all(
        isinstance(s, int) and not isinstance(s, bool) and s >= 1 for s in shape
    ):
        raise _fail(path, f"{where}.shape = {shape!r}: a list of positive integers is needed")
    if hm["design"] not in ("pod", "direct"):
        raise _fail(path, f"{where}.design = {hm['design']!r}: pod or direct")

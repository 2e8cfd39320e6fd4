"""The dataset store: one HDF5 file per sweep, versioned schema, crash-safe commits.

Schema ``shaftrom.dataset`` version 1 (all values SI; read it with plain h5py)::

    /                       attrs: schema, schema_version, spec_name, spec_hash, spec_toml,
                                   solver, numerics_json, base_case_hash, base_case_toml,
                                   code_version, git_commit, created_utc, host, n_samples
    /inputs/<parameter>     (N,) float64, or (N,) UTF-8 strings for a categorical parameter;
                            group attr ``order`` lists the parameters in column order
    /outputs/<name>         (N, *shape) float64, NaN where the sample is not ok;
                            attrs unit, description
    /grids/<name>           fixed grids of the outputs (e.g. ``x_m`` of the profiles)
    /samples/status         (N,) int8: 0 not computed, 1 ok, 2 failed
    /samples/error          (N,) strings, the error of a failed sample ("" otherwise)
    /samples/wall_s         (N,) float64, solve wall time
    /samples/host           (N,) strings
    /samples/case_hash      (N,) strings, content hash of each sample's case
    /samples/seed           (N,) int64
    /samples/provenance     (N,) strings, JSON of the solver's own provenance (mesh hash, ...)

Crash safety: the writer (one process, never a worker) keeps the dataset in memory and commits
it by writing a complete new file next to the target, flushing it to disk and renaming it over
the target (``os.replace`` is atomic on POSIX). A SIGKILL at any moment therefore leaves either
the previous or the new complete file, never a torn one, and every sample committed before the
kill is in it. Each finished sample is committed before the writer waits for the next.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

SCHEMA = "shaftrom.dataset"
SCHEMA_VERSION = 1
MISSING, OK, FAILED = 0, 1, 2
STATUS_NAMES = {MISSING: "not computed", OK: "ok", FAILED: "failed"}

_STR = h5py.string_dtype("utf-8")


class StoreError(ValueError):
    """A dataset file cannot be used (wrong schema, made by another spec, unreadable)."""


@dataclass
class Dataset:
    """A dataset in memory (what :func:`load_dataset` returns and the writer commits).

    Attributes
    ----------
    attrs : dict
        Root attributes (provenance, spec).
    inputs : dict of name -> ndarray
        Input parameters per sample, in ``input_order``.
    input_order : list of str
        Parameter names in column order.
    outputs : dict of name -> ndarray
        Outputs per sample, NaN where not ok.
    output_attrs : dict of name -> dict
        ``unit`` and ``description`` per output.
    grids : dict of name -> ndarray
        Fixed grids.
    status, error, wall_s, host, case_hash, seed, provenance : ndarray
        Per-sample bookkeeping (see the module docstring).
    """

    attrs: dict[str, object]
    inputs: dict[str, np.ndarray]
    input_order: list[str]
    outputs: dict[str, np.ndarray]
    output_attrs: dict[str, dict[str, str]]
    grids: dict[str, np.ndarray]
    status: np.ndarray
    error: np.ndarray
    wall_s: np.ndarray
    host: np.ndarray
    case_hash: np.ndarray
    seed: np.ndarray
    provenance: np.ndarray

    @property
    def n_samples(self) -> int:
        """Number of samples of the sweep (computed or not)."""
        return int(self.status.shape[0])

    def indices(self, status: int) -> np.ndarray:
        """Sample indices with the given status."""
        return np.flatnonzero(self.status == status)

    def input_matrix(self) -> np.ndarray:
        """Numeric inputs as an (N, P) array in ``input_order`` (categoricals excluded)."""
        cols = [self.inputs[n] for n in self.input_order if self.inputs[n].dtype.kind == "f"]
        return np.column_stack(cols) if cols else np.empty((self.n_samples, 0))


def new_dataset(
    *,
    attrs: dict[str, object],
    design: list[dict[str, float | str]],
    input_order: list[str],
    output_specs: list[tuple[str, tuple[int, ...], str, str]],
    grids: dict[str, np.ndarray],
    seeds: np.ndarray,
) -> Dataset:
    """An empty dataset laid out for ``len(design)`` samples."""
    n = len(design)
    inputs: dict[str, np.ndarray] = {}
    for name in input_order:
        vals = [p[name] for p in design]
        if all(isinstance(v, str) for v in vals):
            inputs[name] = np.array(vals, dtype=object)
        else:
            inputs[name] = np.array(vals, dtype=float)
    outputs = {name: np.full((n, *shape), np.nan) for name, shape, _, _ in output_specs}
    output_attrs = {name: {"unit": unit, "description": d} for name, _, unit, d in output_specs}
    return Dataset(
        attrs={**attrs, "schema": SCHEMA, "schema_version": SCHEMA_VERSION, "n_samples": n},
        inputs=inputs,
        input_order=list(input_order),
        outputs=outputs,
        output_attrs=output_attrs,
        grids={k: np.asarray(v, dtype=float) for k, v in grids.items()},
        status=np.zeros(n, dtype=np.int8),
        error=np.array([""] * n, dtype=object),
        wall_s=np.full(n, np.nan),
        host=np.array([""] * n, dtype=object),
        case_hash=np.array([""] * n, dtype=object),
        seed=np.asarray(seeds, dtype=np.int64),
        provenance=np.array([""] * n, dtype=object),
    )


def record(
    ds: Dataset,
    index: int,
    *,
    status: int,
    values: dict[str, np.ndarray] | None,
    error: str,
    wall_s: float,
    host: str,
    case_hash: str,
    provenance: dict[str, str],
) -> None:
    """Put one sample's result into the in-memory dataset (outputs checked against the schema)."""
    if status == OK:
        assert values is not None
        missing = set(ds.outputs) - set(values)
        if missing:
            raise StoreError(f"sample {index}: solver did not return {', '.join(sorted(missing))}")
        for name, arr in ds.outputs.items():
            v = np.asarray(values[name], dtype=float)
            if v.shape != arr.shape[1:]:
                raise StoreError(
                    f"sample {index}: output {name} has shape {v.shape}, "
                    f"schema says {arr.shape[1:]}"
                )
            arr[index] = v
    else:
        for arr in ds.outputs.values():
            arr[index] = np.nan
    ds.status[index] = status
    ds.error[index] = error
    ds.wall_s[index] = wall_s
    ds.host[index] = host
    ds.case_hash[index] = case_hash
    ds.provenance[index] = json.dumps(provenance, sort_keys=True)


def _attr(value: object) -> object:
    if isinstance(value, dict | list | tuple):
        return json.dumps(value, sort_keys=True)
    return value


def commit(ds: Dataset, path: str | Path) -> None:
    """Write ``ds`` to ``path`` atomically (complete temporary file, fsync, rename)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with h5py.File(tmp, "w") as f:
        for k, v in ds.attrs.items():
            f.attrs[k] = _attr(v)
        gi = f.create_group("inputs")
        gi.attrs["order"] = json.dumps(ds.input_order)
        for name in ds.input_order:
            arr = ds.inputs[name]
            gi.create_dataset(name, data=arr, dtype=_STR if arr.dtype == object else "f8")
        go = f.create_group("outputs")
        for name, arr in ds.outputs.items():
            d = go.create_dataset(name, data=arr)
            for k, v in ds.output_attrs[name].items():
                d.attrs[k] = v
        gg = f.create_group("grids")
        for name, arr in ds.grids.items():
            gg.create_dataset(name, data=arr)
        gs = f.create_group("samples")
        gs.create_dataset("status", data=ds.status)
        gs.create_dataset("wall_s", data=ds.wall_s)
        gs.create_dataset("seed", data=ds.seed)
        for name in ("error", "host", "case_hash", "provenance"):
            gs.create_dataset(name, data=getattr(ds, name), dtype=_STR)
        f.flush()
    fd = os.open(tmp, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)
    dfd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


def _str_array(d: h5py.Dataset) -> np.ndarray:
    return np.array(d.asstr()[...], dtype=object)


def load_dataset(path: str | Path) -> Dataset:
    """Read a dataset file into numpy arrays (see the module docstring for the layout).

    Raises
    ------
    StoreError
        Not a shaftrom dataset, or of a schema version this code does not read.
    """
    path = Path(path)
    if not path.is_file():
        raise StoreError(f"dataset file {path} does not exist")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise StoreError(f"{path}: not a readable HDF5 file: {exc}") from exc
    with f:
        if f.attrs.get("schema") != SCHEMA:
            raise StoreError(f"{path}: not a shaftrom dataset (schema attribute missing)")
        version = int(f.attrs["schema_version"])
        if version != SCHEMA_VERSION:
            raise StoreError(f"{path}: schema version {version}; this code reads {SCHEMA_VERSION}")
        attrs = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in f.attrs.items()}
        order = json.loads(f["inputs"].attrs["order"])
        inputs = {}
        for name in order:
            d = f["inputs"][name]
            inputs[name] = _str_array(d) if d.dtype.kind in ("O", "S") else d[...]
        outputs = {k: d[...] for k, d in f["outputs"].items()}
        output_attrs = {k: {a: str(v) for a, v in d.attrs.items()} for k, d in f["outputs"].items()}
        grids = {k: d[...] for k, d in f["grids"].items()}
        s = f["samples"]
        return Dataset(
            attrs=attrs,
            inputs=inputs,
            input_order=order,
            outputs=outputs,
            output_attrs=output_attrs,
            grids=grids,
            status=s["status"][...],
            error=_str_array(s["error"]),
            wall_s=s["wall_s"][...],
            host=_str_array(s["host"]),
            case_hash=_str_array(s["case_hash"]),
            seed=s["seed"][...],
            provenance=_str_array(s["provenance"]),
        )


def to_xarray(ds: Dataset) -> Any:
    """The dataset as an ``xarray.Dataset`` (needs the optional package xarray).

    Dimensions: ``sample``, plus ``<output>_dim<k>`` for array outputs; inputs and per-sample
    bookkeeping become coordinates/variables along ``sample``.
    """
    try:
        import xarray as xr
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("to_xarray needs xarray: pip install xarray") from exc
    data_vars = {}
    for name, arr in ds.outputs.items():
        dims = ("sample", *[f"{name}_dim{k}" for k in range(arr.ndim - 1)])
        data_vars[name] = (dims, arr, ds.output_attrs[name])
    coords = {name: ("sample", ds.inputs[name]) for name in ds.input_order}
    coords["status"] = ("sample", ds.status)
    return xr.Dataset(data_vars, coords=coords, attrs={k: str(v) for k, v in ds.attrs.items()})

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

Integrity: every array carries a ``sha256`` attribute (SHA-256 of its dtype, shape and bytes;
of its UTF-8 strings for a string array) and the root a ``attrs_sha256`` of its attributes;
:func:`load_dataset` recomputes them and refuses a file whose content no longer matches (a bit
flip, an edit). Files written before the checksums were added are read without the check.

Concurrency: :func:`writer_lock` takes an exclusive advisory lock (``fcntl.flock``) on
``.<name>.lock`` beside the target for the whole run, so a second writer of the same file is
refused at once; stale temporaries are removed only when the process that wrote them is gone.

Crash safety: the writer (one process, never a worker) keeps the dataset in memory and commits
it by writing a complete new file next to the target, flushing it to disk and renaming it over
the target (``os.replace`` is atomic on POSIX). A SIGKILL at any moment therefore leaves either
the previous or the new complete file, never a torn one, and every sample committed before the
kill is in it. Each finished sample is committed before the writer waits for the next.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import os
from collections.abc import Iterator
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
#: The groups every dataset file has.
GROUPS = ("inputs", "outputs", "grids", "samples")
#: Per-sample bookkeeping arrays of /samples: name -> numpy kind(s) allowed.
SAMPLE_ARRAYS = {
    "status": "iu",
    "wall_s": "f",
    "seed": "iu",
    "error": "OS",
    "host": "OS",
    "case_hash": "OS",
    "provenance": "OS",
}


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


def array_sha256(arr: np.ndarray) -> str:
    """SHA-256 of an array as stored: strings by their UTF-8 text, numbers by dtype and bytes."""
    h = hashlib.sha256()
    if arr.dtype.kind in "OSU":
        h.update(json.dumps([str(v) for v in np.asarray(arr).ravel()]).encode("utf-8"))
    else:
        a = np.ascontiguousarray(arr)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _attrs_sha256(attrs: dict[str, object]) -> str:
    items = {k: str(v) for k, v in attrs.items() if k != "attrs_sha256"}
    return hashlib.sha256(json.dumps(items, sort_keys=True).encode("utf-8")).hexdigest()


def _put(group: h5py.Group, name: str, arr: np.ndarray, **kw: Any) -> h5py.Dataset:
    d = group.create_dataset(name, data=arr, **kw)
    d.attrs["sha256"] = array_sha256(arr)
    return d


def commit(ds: Dataset, path: str | Path) -> None:
    """Write ``ds`` to ``path`` atomically (complete temporary file, fsync, rename)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with h5py.File(tmp, "w") as f:
        for k, v in ds.attrs.items():
            if k != "attrs_sha256":
                f.attrs[k] = _attr(v)
        f.attrs["attrs_sha256"] = _attrs_sha256(
            {k: (v.item() if isinstance(v, np.generic) else v) for k, v in f.attrs.items()}
        )
        gi = f.create_group("inputs")
        gi.attrs["order"] = json.dumps(ds.input_order)
        for name in ds.input_order:
            arr = ds.inputs[name]
            _put(gi, name, arr, dtype=_STR if arr.dtype == object else "f8")
        go = f.create_group("outputs")
        for name, arr in ds.outputs.items():
            d = _put(go, name, arr)
            for k, v in ds.output_attrs[name].items():
                d.attrs[k] = v
        gg = f.create_group("grids")
        for name, arr in ds.grids.items():
            _put(gg, name, arr)
        gs = f.create_group("samples")
        _put(gs, "status", ds.status)
        _put(gs, "wall_s", ds.wall_s)
        _put(gs, "seed", ds.seed)
        for name in ("error", "host", "case_hash", "provenance"):
            _put(gs, name, getattr(ds, name), dtype=_STR)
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


def _read(path: Path, d: h5py.Dataset, n: int | None, kinds: str, checked: bool) -> np.ndarray:
    """Read one array, check its kind, its length ``n`` and (``checked``) its checksum."""
    where = f"{path}: {d.name}"
    if d.dtype.kind not in kinds:
        raise StoreError(f"{where} has dtype {d.dtype}; expected kind {kinds!r}")
    arr = _str_array(d) if d.dtype.kind in ("O", "S") else d[...]
    if n is not None and (arr.ndim == 0 or arr.shape[0] != n):
        raise StoreError(f"{where} has shape {arr.shape}; the dataset has {n} samples")
    stored = d.attrs.get("sha256")
    if checked and stored is None:
        raise StoreError(f"{where}: the checksum attribute sha256 is missing (edited file?)")
    if stored is not None and str(stored) != array_sha256(arr):
        raise StoreError(f"{where}: checksum mismatch: the file is corrupt or was edited")
    return arr


def _group(path: Path, f: h5py.File, name: str) -> h5py.Group:
    g = f.get(name)
    if not isinstance(g, h5py.Group):
        raise StoreError(f"{path}: group /{name} is missing; groups: {', '.join(GROUPS)}")
    return g


def _load(path: Path, f: h5py.File) -> Dataset:
    if f.attrs.get("schema") != SCHEMA:
        raise StoreError(f"{path}: not a shaftrom dataset (schema attribute missing)")
    try:
        version = int(f.attrs["schema_version"])
        n = int(f.attrs["n_samples"])
    except (KeyError, TypeError, ValueError) as exc:
        raise StoreError(f"{path}: attribute schema_version or n_samples missing or bad") from exc
    if version != SCHEMA_VERSION:
        raise StoreError(f"{path}: schema version {version}; this code reads {SCHEMA_VERSION}")
    if n < 0:
        raise StoreError(f"{path}: attribute n_samples = {n} is negative")
    attrs = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in f.attrs.items()}
    stored = attrs.get("attrs_sha256")
    checked = stored is not None  # files of before the checksums carry none at all
    if checked and str(stored) != _attrs_sha256(attrs):
        raise StoreError(f"{path}: root attributes: checksum mismatch (corrupt or edited)")
    gi, go, gg, gs = (_group(path, f, g) for g in GROUPS)
    try:
        order = json.loads(gi.attrs["order"])
    except (KeyError, TypeError, ValueError) as exc:
        raise StoreError(f"{path}: /inputs attribute order missing or not JSON") from exc
    if not isinstance(order, list) or not all(isinstance(o, str) for o in order):
        raise StoreError(f"{path}: /inputs attribute order must be a list of names")
    inputs = {}
    for name in order:
        if not isinstance(gi.get(name), h5py.Dataset):
            raise StoreError(f"{path}: /inputs/{name} (listed in order) is missing")
        inputs[name] = _read(path, gi[name], n, "fOS", checked)
    outputs, output_attrs = {}, {}
    for k, d in go.items():
        if not isinstance(d, h5py.Dataset):
            raise StoreError(f"{path}: /outputs/{k} is not an array")
        outputs[k] = _read(path, d, n, "f", checked)
        output_attrs[k] = {a: str(v) for a, v in d.attrs.items() if a != "sha256"}
    grids = {}
    for k, d in gg.items():
        if not isinstance(d, h5py.Dataset):
            raise StoreError(f"{path}: /grids/{k} is not an array")
        grids[k] = _read(path, d, None, "f", checked)
    samples = {}
    for name, kinds in SAMPLE_ARRAYS.items():
        if not isinstance(gs.get(name), h5py.Dataset):
            raise StoreError(f"{path}: /samples/{name} is missing")
        samples[name] = _read(path, gs[name], n, kinds, checked)
    bad = set(np.unique(samples["status"]).tolist()) - set(STATUS_NAMES)
    if bad:
        raise StoreError(
            f"{path}: /samples/status holds {sorted(bad)}; allowed: 0 (not computed), 1, 2"
        )
    return Dataset(
        attrs=attrs,
        inputs=inputs,
        input_order=order,
        outputs=outputs,
        output_attrs=output_attrs,
        grids=grids,
        status=samples["status"].astype(np.int8),
        error=samples["error"],
        wall_s=samples["wall_s"],
        host=samples["host"],
        case_hash=samples["case_hash"],
        seed=samples["seed"].astype(np.int64),
        provenance=samples["provenance"],
    )


def load_dataset(path: str | Path) -> Dataset:
    """Read a dataset file into numpy arrays (see the module docstring for the layout).

    Structure, lengths, dtypes and checksums are checked; the error names file and field.

    Raises
    ------
    StoreError
        Not a shaftrom dataset, of a schema version this code does not read, incomplete,
        inconsistent, or corrupt (a checksum does not match).
    """
    path = Path(path)
    if not path.is_file():
        raise StoreError(f"dataset file {path} does not exist")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise StoreError(f"{path}: not a readable HDF5 file: {exc}") from exc
    try:
        with f:
            return _load(path, f)
    except StoreError:
        raise
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as exc:
        # h5py reports damaged metadata or chunks with these
        raise StoreError(f"{path}: damaged HDF5 content: {exc}") from exc


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temporaries(path: str | Path) -> list[Path]:
    """Delete the commit temporaries of ``path`` whose writing process is gone (or is us)."""
    path = Path(path)
    removed = []
    for tmp in path.parent.glob(f".{path.name}.*.tmp"):
        pid_text = tmp.name[len(path.name) + 2 : -len(".tmp")]
        if not pid_text.isdigit():
            continue
        pid = int(pid_text)
        if pid == os.getpid() or not _pid_alive(pid):
            tmp.unlink(missing_ok=True)
            removed.append(tmp)
    return removed


@contextlib.contextmanager
def writer_lock(path: str | Path) -> Iterator[Path]:
    """Hold an exclusive lock on the dataset ``path`` for one writer (see the module docstring).

    Raises
    ------
    StoreError
        Another process holds the lock: it is writing the same file.
    """
    path = Path(path)
    lock = path.with_name(f".{path.name}.lock")
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise StoreError(
                    f"{path} is being written by another process (lock {lock} is held); "
                    f"wait for it to finish or use another --out"
                ) from exc
            raise
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield lock
    finally:
        os.close(fd)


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

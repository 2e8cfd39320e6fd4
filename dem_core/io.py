"""HDF5 checkpoints of a simulation state (arrays, scalars, provenance)."""

from __future__ import annotations

import datetime
import json
import platform

import h5py
import numba
import numpy as np

FORMAT = "dem_core.checkpoint/1"


def save_state(path, arrays: dict, scalars: dict, provenance: dict) -> None:
    """Write ``arrays`` (datasets, exact dtypes) and ``scalars`` (attributes) to ``path``.

    Parameters
    ----------
    path : str or os.PathLike
        Output file (overwritten).
    arrays : dict of str to ndarray
        State arrays; stored bit for bit.
    scalars : dict of str to float or int
        Scalar settings (time step [s], skin [m], ...).
    provenance : dict
        Free-form, JSON-serialisable description stored with the file.
    """
    with h5py.File(path, "w") as f:
        f.attrs["format"] = FORMAT
        f.attrs["created_utc"] = datetime.datetime.now(datetime.UTC).isoformat()
        f.attrs["numba"] = numba.__version__
        f.attrs["numpy"] = np.__version__
        f.attrs["python"] = platform.python_version()
        f.attrs["provenance"] = json.dumps(provenance, default=str)
        g = f.create_group("state")
        for k, a in arrays.items():
            g.create_dataset(k, data=a)
        for k, v in scalars.items():
            g.attrs[k] = v


def load_state(
    path, array_names, scalar_names, optional=(), scalar_defaults=None
) -> tuple[dict, dict]:
    """Read a file written by :func:`save_state`; returns ``(arrays, scalars)``.

    Array names in ``optional`` and scalar names in ``scalar_defaults`` (name -> value) may be
    missing (files written before they existed)."""
    scalar_defaults = scalar_defaults or {}
    with h5py.File(path, "r") as f:
        if f.attrs.get("format") != FORMAT:
            raise ValueError(f"{path}: not a {FORMAT} file")
        g = f["state"]
        arrays = {
            k: np.ascontiguousarray(g[k][()]) for k in array_names if k in g or k not in optional
        }
        scalars = {
            k: g.attrs[k].item() if k in g.attrs or k not in scalar_defaults else scalar_defaults[k]
            for k in scalar_names
        }
    return arrays, scalars

"""VTK XML output of the particles for ParaView (written by hand, no VTK dependency).

One ``.vtu`` file (UnstructuredGrid, one vertex cell per particle) per snapshot, with point
data ``radius`` [m], ``velocity`` [m/s], ``angular_velocity`` [rad/s], ``id`` (index in the
simulation) and ``state`` (1 mobile, 2 fixed); a ``.pvd`` collection ties the snapshots of a
run to their times. Use ParaView's Glyph filter (sphere, scale by ``radius``, factor 2) to
draw the spheres. Format: VTK file formats, "XML File Formats" (kitware.com, VTK 9 docs);
binary arrays are inline base64 with a UInt64 byte-count header encoded separately, as VTK's
own writer does.
"""

from __future__ import annotations

import base64
import json
from collections.abc import Sequence
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from ._kernels.neighbors import REMOVED
from .simulation import Simulation

_VTK_TYPES = {
    np.dtype("float64"): "Float64",
    np.dtype("float32"): "Float32",
    np.dtype("int64"): "Int64",
    np.dtype("int32"): "Int32",
    np.dtype("uint8"): "UInt8",
}
VTK_VERTEX = 1


def _data_array(name: str, a: np.ndarray, binary: bool) -> str:
    a = np.ascontiguousarray(a)
    if a.dtype not in _VTK_TYPES:
        raise ValueError(f"array {name!r}: dtype {a.dtype} has no VTK type here")
    ncomp = 1 if a.ndim == 1 else a.shape[1]
    head = (
        f'<DataArray type="{_VTK_TYPES[a.dtype]}" Name={quoteattr(name)} '
        f'NumberOfComponents="{ncomp}" format="{"binary" if binary else "ascii"}">'
    )
    if binary:
        raw = a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes()
        body = (
            base64.b64encode(np.uint64(len(raw)).astype("<u8").tobytes()).decode()
            + base64.b64encode(raw).decode()
        )
    elif a.dtype.kind == "f":
        body = " ".join(repr(float(q)) for q in a.ravel())
    else:
        body = " ".join(str(int(q)) for q in a.ravel())
    return f"{head}\n{body}\n</DataArray>\n"


def write_vtu(path, sim: Simulation, *, binary: bool = True, provenance: dict | None = None):
    """Write the particles of ``sim`` in the simulation (mobile and fixed) to a ``.vtu`` file.

    Parameters
    ----------
    path : str or os.PathLike
        Output file (overwritten).
    sim : Simulation
        The state to write; removed particles are left out.
    binary : bool
        Inline base64 arrays (smaller, exact) or ASCII (readable; floats written with
        ``repr``, i.e. round-trip exact too).
    provenance : dict, optional
        JSON-serialisable description, stored with the time and step in an XML comment.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    state = sim.array("alive")
    keep = state != REMOVED
    ids = np.flatnonzero(keep).astype(np.int64)
    n = ids.size
    meta = {"time_s": sim.time_s, "step": sim.step, "provenance": provenance or {}}
    comment = json.dumps(meta, default=str).replace("--", "- -")
    parts = [
        '<?xml version="1.0"?>\n',
        f"<!-- dem_core snapshot {comment} -->\n",
        '<VTKFile type="UnstructuredGrid" version="1.0" byte_order="LittleEndian" '
        'header_type="UInt64">\n<UnstructuredGrid>\n',
        f'<Piece NumberOfPoints="{n}" NumberOfCells="{n}">\n',
        '<PointData Scalars="radius" Vectors="velocity">\n',
        _data_array("radius", sim.array("radius")[keep], binary),
        _data_array("velocity", sim.array("v")[keep], binary),
        _data_array("angular_velocity", sim.array("w")[keep], binary),
        _data_array("id", ids, binary),
        _data_array("state", state[keep], binary),
        "</PointData>\n<Points>\n",
        _data_array("Points", sim.array("x")[keep], binary),
        "</Points>\n<Cells>\n",
        _data_array("connectivity", np.arange(n, dtype=np.int64), binary),
        _data_array("offsets", np.arange(1, n + 1, dtype=np.int64), binary),
        _data_array("types", np.full(n, VTK_VERTEX, dtype=np.uint8), binary),
        "</Cells>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n",
    ]
    path = Path(path)
    path.write_text("".join(parts), encoding="ascii")
    return path


def write_pvd(path, files: Sequence, times_s: Sequence[float]) -> Path:
    """Write a ParaView collection (``.pvd``) listing ``files`` (paths relative to the
    collection's folder or absolute) at ``times_s`` [s]."""
    if len(files) != len(times_s):
        raise ValueError(f"{len(files)} files but {len(times_s)} times")
    path = Path(path)
    rows = []
    for f, t in zip(files, times_s, strict=True):
        fp = Path(f)
        rel = (
            fp.relative_to(path.parent)
            if fp.is_absolute() and fp.is_relative_to(path.parent)
            else fp
        )
        rows.append(f'<DataSet timestep="{float(t)!r}" part="0" file={quoteattr(str(rel))}/>\n')
    path.write_text(
        '<?xml version="1.0"?>\n<VTKFile type="Collection" version="1.0" '
        'byte_order="LittleEndian">\n<Collection>\n'
        + "".join(rows)
        + "</Collection>\n</VTKFile>\n",
        encoding="ascii",
    )
    return path

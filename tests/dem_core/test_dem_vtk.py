"""VTU/PVD output: well-formed XML with the right counts and arrays that decode exactly."""

from __future__ import annotations

import base64
import xml.etree.ElementTree as ET

import numpy as np
import pytest

import dem_core as dc
from dem_core.vtk import write_pvd, write_vtu

LAW = dc.ContactParameters(friction=0.3, collision_time_s=1e-3, restitution=0.5)
TYPES = {"Float64": "<f8", "Int64": "<i8", "UInt8": "u1"}


def _sim():
    rng = np.random.default_rng(0)
    n = 12
    x = np.column_stack([np.arange(n) * 0.01, np.zeros(n), np.full(n, 0.05)])
    v = rng.normal(size=(n, 3))
    v[3] = 0.0
    fixed = np.zeros(n, dtype=bool)
    fixed[3] = True
    sim = dc.Simulation(
        radius_m=rng.uniform(0.002, 0.004, n),
        density_kg_m3=2500.0,
        positions_m=x,
        velocities_m_s=v,
        contact_pp=LAW,
        contact_pw=LAW,
        fixed=fixed,
        removal_box_m=((-1, -1, 0.0), (0.105, 1, 1)),  # particle 11 (x = 0.11) leaves
    )
    sim.run(10)
    return sim


def _decode(da: ET.Element) -> np.ndarray:
    dt = TYPES[da.get("type")]
    text = da.text.strip()
    if da.get("format") == "ascii":
        return np.array(text.split(), dtype=dt)
    nbytes = int(np.frombuffer(base64.b64decode(text[:12]), "<u8")[0])  # UInt64 header
    raw = base64.b64decode(text[12:])
    assert len(raw) == nbytes
    return np.frombuffer(raw, dt)


@pytest.mark.parametrize("binary", [True, False])
def test_vtu_parses_with_counts_and_exact_arrays(tmp_path, binary):
    sim = _sim()
    assert sim.n_removed == 1
    path = write_vtu(tmp_path / "s.vtu", sim, binary=binary, provenance={"seed": 0})
    root = ET.parse(path).getroot()
    assert root.get("type") == "UnstructuredGrid" and root.get("header_type") == "UInt64"
    piece = root.find("UnstructuredGrid/Piece")
    assert piece.get("NumberOfPoints") == "11" and piece.get("NumberOfCells") == "11"
    arrays = {da.get("Name"): da for da in root.iter("DataArray")}
    keep = sim.array("alive") != 0
    pts = _decode(arrays["Points"]).reshape(-1, 3)
    assert np.array_equal(pts, sim.array("x")[keep])
    assert np.array_equal(_decode(arrays["velocity"]).reshape(-1, 3), sim.array("v")[keep])
    assert np.array_equal(_decode(arrays["radius"]), sim.array("radius")[keep])
    assert np.array_equal(_decode(arrays["id"]), np.arange(11))
    assert list(_decode(arrays["state"])) == [1, 1, 1, 2] + [1] * 7
    assert np.array_equal(_decode(arrays["offsets"]), np.arange(1, 12))
    assert set(_decode(arrays["types"])) == {1}
    assert arrays["velocity"].get("NumberOfComponents") == "3"


def test_vtu_reads_with_meshio_and_pvd_lists_snapshots(tmp_path):
    sim = _sim()
    files, times = [], []
    for k in range(2):
        files.append(write_vtu(tmp_path / f"s{k}.vtu", sim))
        times.append(sim.time_s)
        sim.run(5)
    pvd = write_pvd(tmp_path / "run.pvd", files, times)
    sets = ET.parse(pvd).getroot().findall("Collection/DataSet")
    assert [d.get("file") for d in sets] == ["s0.vtu", "s1.vtu"]
    assert [float(d.get("timestep")) for d in sets] == times
    with pytest.raises(ValueError, match="2 files but 1 times"):
        write_pvd(tmp_path / "bad.pvd", files, times[:1])
    meshio = pytest.importorskip("meshio")
    m = meshio.read(files[1])
    assert m.points.shape == (11, 3)
    assert m.point_data["velocity"].shape == (11, 3)

"""gmsh meshing of tagged domains and the on-disk cache."""

from __future__ import annotations

import numpy as np
import pytest

from fem_core.domain import INTERNAL, OUTLET, TOP, WALL, CircleHole, Domain2D, PolygonHole
from fem_core.mesh import MeshOptions, build_mesh, mesh_key


def hopper_domain() -> Domain2D:
    return Domain2D(
        vertices=(
            (-0.05, 0.0),
            (0.05, 0.0),
            (0.1, 0.0),
            (0.6, 0.8),
            (0.6, 2.3),
            (-0.6, 2.3),
            (-0.6, 0.8),
            (-0.1, 0.0),
        ),
        segment_tags=(OUTLET, WALL, WALL, WALL, TOP, WALL, WALL, WALL),
        circles=(CircleHole(0.3, 1.5, 0.05), CircleHole(-0.3, 1.5, 0.05)),
        polygons=(PolygonHole(((-0.15, 0.5), (0.15, 0.5), (0.0, 0.8))),),
    )


def test_mesh_has_named_boundaries_and_area(tmp_path) -> None:
    domain = hopper_domain()
    mesh = build_mesh(domain, MeshOptions(0.1), cache_dir=tmp_path)
    assert set(mesh.boundaries) == {OUTLET, WALL, TOP, INTERNAL}
    area = float(np.sum(_areas(mesh)))
    # Circles are polygons in the mesh: the area is slightly above the exact one.
    assert area == pytest.approx(domain.area_m2, rel=2e-3)
    mid = mesh.p[:, mesh.facets[:, mesh.boundaries[OUTLET]]].mean(axis=1)
    assert np.all(np.abs(mid[1]) < 1e-12) and np.all(np.abs(mid[0]) < 0.05)
    mid = mesh.p[:, mesh.facets[:, mesh.boundaries[INTERNAL]]].mean(axis=1)
    r = np.hypot(np.abs(mid[0]) - 0.3, mid[1] - 1.5)
    on_circle = r < 0.06
    assert on_circle.sum() > 10


def test_refinement_near_outlet(tmp_path) -> None:
    mesh = build_mesh(hopper_domain(), MeshOptions(0.1, refine_factor=4.0), cache_dir=tmp_path)
    lengths = np.linalg.norm(mesh.p[:, mesh.facets[0]] - mesh.p[:, mesh.facets[1]], axis=0)
    mid = 0.5 * (mesh.p[:, mesh.facets[0]] + mesh.p[:, mesh.facets[1]])
    near = np.hypot(mid[0], mid[1]) < 0.05
    far = mid[1] > 2.0
    assert lengths[near].mean() < 0.5 * lengths[far].mean()


def test_cache_round_trip(tmp_path) -> None:
    domain, options = hopper_domain(), MeshOptions(0.1)
    first = build_mesh(domain, options, cache_dir=tmp_path)
    assert (tmp_path / f"{mesh_key(domain, options)}.npz").exists()
    second = build_mesh(domain, options, cache_dir=tmp_path)
    np.testing.assert_array_equal(first.t, second.t)
    for tag in first.boundaries:
        np.testing.assert_array_equal(first.boundaries[tag], second.boundaries[tag])
    assert mesh_key(domain, MeshOptions(0.05)) != mesh_key(domain, options)


def _areas(mesh) -> np.ndarray:
    p = mesh.p[:, mesh.t]
    return 0.5 * np.abs(
        (p[0, 1] - p[0, 0]) * (p[1, 2] - p[1, 0]) - (p[0, 2] - p[0, 0]) * (p[1, 1] - p[1, 0])
    )

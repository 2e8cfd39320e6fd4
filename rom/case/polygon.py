"""Plane polygons in the (x, z) cross-section: inside test, distances and crossings, vectorised.

One definition for every user of the case geometry: the case's own validation (points given as
scalars), the DEM lattice and clearance tests (arrays of points) and the coupling grid's open
fractions. A polygon is a sequence of ``(x, z)`` vertices [m], closed implicitly (the last vertex
joins the first). Points exactly on an edge may count as inside or outside; callers that care
add a distance test.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

Point = tuple[float, float]


def _edges(poly: Sequence[Point]) -> list[tuple[Point, Point]]:
    """Consecutive vertex pairs of a closed polygon."""
    n = len(poly)
    return [(poly[k], poly[(k + 1) % n]) for k in range(n)]


def segment_distance(px: ArrayLike, pz: ArrayLike, a: Point, b: Point) -> np.ndarray:
    """Distance of points ``(px, pz)`` to the segment ``a``-``b`` [m].

    Parameters
    ----------
    px, pz : array_like
        Point coordinates [m] (any common shape, scalars included).
    a, b : tuple of float
        Segment end points ``(x, z)`` [m]; ``a == b`` gives the distance to that point.
    """
    px, pz = np.asarray(px, dtype=float), np.asarray(pz, dtype=float)
    ax, az = a
    dx, dz = b[0] - ax, b[1] - az
    length2 = dx * dx + dz * dz
    if length2 == 0.0:
        t = np.zeros(np.broadcast(px, pz).shape)
    else:
        t = np.clip(((px - ax) * dx + (pz - az) * dz) / length2, 0.0, 1.0)
    return np.hypot(px - ax - t * dx, pz - az - t * dz)


def polygon_distance(px: ArrayLike, pz: ArrayLike, poly: Sequence[Point]) -> np.ndarray:
    """Distance of points to the boundary of a polygon [m] (unsigned)."""
    return np.min([segment_distance(px, pz, a, b) for a, b in _edges(poly)], axis=0)


def inside_polygon(px: ArrayLike, pz: ArrayLike, poly: Sequence[Point]) -> np.ndarray:
    """Even-odd (ray casting along +x) test of points against a polygon, a bool array."""
    px, pz = np.asarray(px, dtype=float), np.asarray(pz, dtype=float)
    inside = np.zeros(np.broadcast(px, pz).shape, dtype=bool)
    for (x1, z1), (x2, z2) in _edges(poly):
        crosses = (z1 > pz) != (z2 > pz)
        # horizontal edges never cross: their division by zero is masked
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x1 + (pz - z1) * (x2 - x1) / (z2 - z1)
        inside ^= crosses & (px < xc)
    return inside


def segments_intersect(a: Point, b: Point, c: Point, d: Point) -> bool:
    """Whether the segments ``a``-``b`` and ``c``-``d`` cross properly (touching does not count)."""

    def orient(p: Point, q: Point, r: Point) -> float:
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    o1, o2 = orient(a, b, c), orient(a, b, d)
    o3, o4 = orient(c, d, a), orient(c, d, b)
    return (o1 * o2 < 0.0) and (o3 * o4 < 0.0)

"""Two-dimensional domain descriptions: what the mesher meshes.

A :class:`Domain2D` is an outer polygon whose segments carry boundary tags (``wall``,
``outlet``, ``top``, ``gas_inlet``, ...) plus circular and polygonal holes whose boundaries carry
the tag :data:`INTERNAL`. Everything is in metres, in the (x, z) plane of the cross-section
(x horizontal, z vertical, up). The description is frozen and hashable so that meshes can be
cached by it.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field

import numpy as np

WALL = "wall"
OUTLET = "outlet"
TOP = "top"
GAS_INLET = "gas_inlet"
INTERNAL = "internal"
AXIS = "axis"
#: Tags the solvers understand; other tags are allowed and treated as walls by the solid solver.
KNOWN_TAGS = (WALL, OUTLET, TOP, GAS_INLET, INTERNAL)


@dataclass(frozen=True)
class CircleHole:
    """A circular hole (e.g. the cross-section of a horizontal cylinder insert).

    Parameters
    ----------
    x_m, z_m : float
        Centre (m).
    radius_m : float
        Radius (m), positive.
    """

    x_m: float
    z_m: float
    radius_m: float

    def __post_init__(self) -> None:
        if not self.radius_m > 0.0:
            raise ValueError(f"radius_m must be positive, got {self.radius_m}")


@dataclass(frozen=True)
class PolygonHole:
    """A polygonal hole (e.g. the triangular cross-section of a Christmas-tree insert).

    Parameters
    ----------
    vertices : tuple of (float, float)
        Corner points (m), at least three, in either orientation, not self-intersecting.
    """

    vertices: tuple[tuple[float, float], ...]

    def __post_init__(self) -> None:
        if len(self.vertices) < 3:
            raise ValueError("a polygonal hole needs at least three vertices")


@dataclass(frozen=True)
class Domain2D:
    """A polygonal domain with tagged boundary segments and holes.

    Parameters
    ----------
    vertices : tuple of (float, float)
        Outer boundary corner points (m), counter-clockwise, not repeated at the end.
    segment_tags : tuple of str
        ``segment_tags[i]`` tags the segment from ``vertices[i]`` to ``vertices[i + 1]`` (the last
        one closes the polygon).
    circles : tuple of CircleHole
        Circular holes, tagged :data:`INTERNAL`.
    polygons : tuple of PolygonHole
        Polygonal holes, tagged :data:`INTERNAL`.
    refine_tags : tuple of str
        Boundary tags near which the mesh is refined (default: the outlet and the internals).
    """

    vertices: tuple[tuple[float, float], ...]
    segment_tags: tuple[str, ...]
    circles: tuple[CircleHole, ...] = ()
    polygons: tuple[PolygonHole, ...] = ()
    refine_tags: tuple[str, ...] = field(default=(OUTLET, INTERNAL))

    def __post_init__(self) -> None:
        if len(self.vertices) < 3:
            raise ValueError("the outer boundary needs at least three vertices")
        if len(self.segment_tags) != len(self.vertices):
            raise ValueError(
                f"{len(self.segment_tags)} segment tags for {len(self.vertices)} segments"
            )
        if signed_area(self.vertices) <= 0.0:
            raise ValueError("outer vertices must be counter-clockwise (positive area)")

    @property
    def tags(self) -> tuple[str, ...]:
        """All boundary tags present, in first-seen order."""
        seen = list(dict.fromkeys(self.segment_tags))
        if (self.circles or self.polygons) and INTERNAL not in seen:
            seen.append(INTERNAL)
        return tuple(seen)

    @property
    def area_m2(self) -> float:
        """Area of the domain without the holes (m^2)."""
        area = signed_area(self.vertices)
        area -= sum(np.pi * c.radius_m**2 for c in self.circles)
        area -= sum(abs(signed_area(p.vertices)) for p in self.polygons)
        return float(area)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, z_min, z_max)`` of the outer boundary (m)."""
        v = np.asarray(self.vertices, dtype=float)
        return (
            float(v[:, 0].min()),
            float(v[:, 0].max()),
            float(v[:, 1].min()),
            float(v[:, 1].max()),
        )

    def segments(self, tag: str) -> list[tuple[tuple[float, float], tuple[float, float]]]:
        """The outer segments carrying ``tag``, as pairs of end points (m)."""
        n = len(self.vertices)
        return [
            (self.vertices[i], self.vertices[(i + 1) % n])
            for i in range(n)
            if self.segment_tags[i] == tag
        ]

    def digest(self) -> str:
        """A stable SHA-256 hex digest of the description (for caching)."""
        payload = json.dumps(asdict(self), sort_keys=True, default=float)
        return hashlib.sha256(payload.encode()).hexdigest()


def signed_area(vertices: tuple[tuple[float, float], ...] | np.ndarray) -> float:
    """Signed area of a polygon (m^2), positive when counter-clockwise (shoelace formula)."""
    v = np.asarray(vertices, dtype=float)
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def rectangle(
    width_m: float,
    height_m: float,
    tags: tuple[str, str, str, str] = (WALL, WALL, TOP, WALL),
    x0_m: float = 0.0,
    z0_m: float = 0.0,
) -> Domain2D:
    """A rectangle ``[x0, x0 + width] x [z0, z0 + height]``.

    Parameters
    ----------
    width_m, height_m : float
        Size (m).
    tags : tuple of 4 str
        Tags of the bottom, right, top and left sides.
    x0_m, z0_m : float
        Lower-left corner (m).
    """
    x1, z1 = x0_m + width_m, z0_m + height_m
    return Domain2D(
        vertices=((x0_m, z0_m), (x1, z0_m), (x1, z1), (x0_m, z1)),
        segment_tags=tags,
        refine_tags=(),
    )


def tube_domain(radius_m: float, height_m: float) -> Domain2D:
    """The (r, z) half-plane of a vertical tube for axisymmetric solves.

    Tags: ``gas_inlet`` (bottom, z = 0), ``wall`` (r = radius), ``top`` (bed surface) and
    ``axis`` (r = 0, a natural symmetry boundary for the gas solver).
    """
    return Domain2D(
        vertices=((0.0, 0.0), (radius_m, 0.0), (radius_m, height_m), (0.0, height_m)),
        segment_tags=(GAS_INLET, WALL, TOP, AXIS),
        refine_tags=(),
    )

"""Rigid, fixed walls: planes, convex polygons, boxes and surfaces of revolution.

A sphere touches a wall where its centre is closer than its radius to the wall's nearest point
``q`` (face, edge or corner); the normal points from ``q`` to the centre and the overlap is
``r - |x - q|``. Planes are one-sided half-spaces (the solid lies behind the normal); polygons and
surfaces of revolution are thin two-sided shells; boxes are solid. Every wall can be present
only during a time window, which models a slide gate that opens at a given time.

Kernel layouts (one row of ``WALL_FLOATS`` floats per wall):

* plane: point (3), unit normal (3);
* polygon: unit normal (3), vertex count, vertices (3 each, counter-clockwise about the normal);
* box: lower corner (3), upper corner (3);
* revolved: axis point (3), unit axis (3), meridian segment ``(s0, rho0, s1, rho1)`` (axial
  coordinate and radius of its two ends).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ._kernels.contact import (
    BOX,
    LAW_SIZE,
    MAX_POLYGON_VERTICES,
    PLANE,
    POLYGON,
    REVOLVED,
    WALL_FLOATS,
)
from .params import ContactParameters

Vec = tuple[float, float, float]


def _unit(v) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    n = float(np.linalg.norm(a))
    if n == 0.0:
        raise ValueError("zero-length direction")
    return a / n


@dataclass(frozen=True, kw_only=True)
class _WallBase:
    active_from_s: float = 0.0
    active_until_s: float = math.inf
    contact: ContactParameters | None = None
    name: str = ""


@dataclass(frozen=True, kw_only=True)
class Plane(_WallBase):
    """Infinite plane through ``point_m`` with the free side along ``normal``."""

    point_m: Vec = (0.0, 0.0, 0.0)
    normal: Vec = (0.0, 0.0, 1.0)

    def kernel_row(self) -> tuple[int, np.ndarray]:
        row = np.zeros(WALL_FLOATS)
        row[0:3] = self.point_m
        row[3:6] = _unit(self.normal)
        return PLANE, row


@dataclass(frozen=True, kw_only=True)
class ConvexPolygon(_WallBase):
    """Finite planar convex polygon (a hopper panel), two-sided.

    ``vertices_m`` is a sequence of 3 to 8 coplanar points [m] in order around the boundary.
    """

    vertices_m: tuple[Vec, ...] = ()

    def kernel_row(self) -> tuple[int, np.ndarray]:
        p = np.asarray(self.vertices_m, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3 or not 3 <= len(p) <= MAX_POLYGON_VERTICES:
            raise ValueError(f"a polygon needs 3..{MAX_POLYGON_VERTICES} vertices of 3 coordinates")
        # Newell's normal: the vertex order is then counter-clockwise about it
        nrm = np.zeros(3)
        for k in range(len(p)):
            a, b = p[k], p[(k + 1) % len(p)]
            nrm += np.array(
                [
                    (a[1] - b[1]) * (a[2] + b[2]),
                    (a[2] - b[2]) * (a[0] + b[0]),
                    (a[0] - b[0]) * (a[1] + b[1]),
                ]
            )
        nrm = _unit(nrm)
        off = (p - p[0]) @ nrm
        scale = float(np.max(np.linalg.norm(p - p[0], axis=1)))
        if np.max(np.abs(off)) > 1e-9 * max(scale, 1.0):
            raise ValueError("polygon vertices are not coplanar")
        for k in range(len(p)):
            e = p[(k + 1) % len(p)] - p[k]
            f = p[(k + 2) % len(p)] - p[(k + 1) % len(p)]
            if np.dot(np.cross(e, f), nrm) < -1e-12 * scale**2:
                raise ValueError("polygon is not convex")
        row = np.zeros(WALL_FLOATS)
        row[0:3] = nrm
        row[3] = len(p)
        row[4 : 4 + 3 * len(p)] = p.ravel()
        return POLYGON, row


def rectangle(center_m: Vec, u: Vec, v: Vec, half_u_m: float, half_v_m: float, **kw):
    """Rectangle ``center +- half_u u +- half_v v`` (``u``, ``v`` orthogonal directions)."""
    c = np.asarray(center_m, dtype=float)
    eu, ev = _unit(u), _unit(v)
    if abs(float(eu @ ev)) > 1e-12:
        raise ValueError("rectangle directions must be orthogonal")
    corners = [c - half_u_m * eu - half_v_m * ev, c + half_u_m * eu - half_v_m * ev]
    corners += [c + half_u_m * eu + half_v_m * ev, c - half_u_m * eu + half_v_m * ev]
    return ConvexPolygon(vertices_m=tuple(tuple(map(float, q)) for q in corners), **kw)


@dataclass(frozen=True, kw_only=True)
class Box(_WallBase):
    """Solid axis-aligned box ``[lo, hi]`` (the slab silo's floor plates)."""

    lo_m: Vec = (0.0, 0.0, 0.0)
    hi_m: Vec = (1.0, 1.0, 1.0)

    def kernel_row(self) -> tuple[int, np.ndarray]:
        if any(h < lo for lo, h in zip(self.lo_m, self.hi_m, strict=True)):
            raise ValueError("box hi must be >= lo")
        row = np.zeros(WALL_FLOATS)
        row[0:3] = self.lo_m
        row[3:6] = self.hi_m
        return BOX, row


@dataclass(frozen=True, kw_only=True)
class RevolvedSegment(_WallBase):
    """Surface swept by a meridian segment about an axis (cylinder, cone, frustum, disc).

    ``axis_point_m`` and unit ``axis`` define the axis; the segment runs from axial coordinate
    ``s0_m`` at radius ``rho0_m`` to ``s1_m`` at ``rho1_m`` (all in metres).
    """

    axis_point_m: Vec = (0.0, 0.0, 0.0)
    axis: Vec = (0.0, 0.0, 1.0)
    s0_m: float = 0.0
    rho0_m: float = 1.0
    s1_m: float = 1.0
    rho1_m: float = 1.0

    def kernel_row(self) -> tuple[int, np.ndarray]:
        if self.rho0_m < 0.0 or self.rho1_m < 0.0:
            raise ValueError("radii must be >= 0")
        row = np.zeros(WALL_FLOATS)
        row[0:3] = self.axis_point_m
        row[3:6] = _unit(self.axis)
        row[6:10] = (self.s0_m, self.rho0_m, self.s1_m, self.rho1_m)
        return REVOLVED, row


def cylinder(base_m: Vec, axis: Vec, radius_m: float, length_m: float, *, caps=False, **kw):
    """Finite cylinder from ``base_m`` along ``axis`` (any direction): the lateral surface, plus
    the two end discs if ``caps`` (a solid insert). Returns a list of walls."""
    walls = [
        RevolvedSegment(
            axis_point_m=base_m,
            axis=axis,
            s0_m=0.0,
            rho0_m=radius_m,
            s1_m=length_m,
            rho1_m=radius_m,
            **kw,
        )
    ]
    if caps:
        for s in (0.0, length_m):
            walls.append(
                RevolvedSegment(
                    axis_point_m=base_m,
                    axis=axis,
                    s0_m=s,
                    rho0_m=0.0,
                    s1_m=s,
                    rho1_m=radius_m,
                    **kw,
                )
            )
    return walls


def cone(apex_m: Vec, axis: Vec, height_m: float, base_radius_m: float, **kw) -> RevolvedSegment:
    """Cone surface with its apex at ``apex_m``, opening along ``axis`` to ``base_radius_m`` at
    distance ``height_m``."""
    return RevolvedSegment(
        axis_point_m=apex_m,
        axis=axis,
        s0_m=0.0,
        rho0_m=0.0,
        s1_m=height_m,
        rho1_m=base_radius_m,
        **kw,
    )


def slide_gate(wall, open_time_s: float):
    """The same wall, removed at ``open_time_s`` [s] (a slide gate opening instantaneously)."""
    return replace(wall, active_until_s=float(open_time_s))


@dataclass(frozen=True)
class WallTable:
    """Kernel arrays of a wall set (internal)."""

    kind: np.ndarray = field(repr=False)
    floats: np.ndarray = field(repr=False)
    law: np.ndarray = field(repr=False)
    on: np.ndarray = field(repr=False)
    off: np.ndarray = field(repr=False)


def wall_table(walls, default_contact: ContactParameters) -> WallTable:
    """Pack walls into kernel arrays; walls without their own law use ``default_contact``."""
    walls = list(walls)
    if len(walls) > 63:
        raise ValueError("at most 63 walls (one bit each in the candidate mask)")
    n = len(walls)
    kind = np.zeros(n, dtype=np.int64)
    floats = np.zeros((n, WALL_FLOATS))
    law = np.zeros((n, LAW_SIZE))
    on = np.zeros(n)
    off = np.zeros(n)
    for k, wl in enumerate(walls):
        kind[k], floats[k] = wl.kernel_row()
        law[k] = (wl.contact or default_contact).as_array()
        on[k] = wl.active_from_s
        off[k] = wl.active_until_s
    return WallTable(kind, floats, law, on, off)

"""Each contact counted once: periodic cell stencils and adjacent wall primitives."""

from __future__ import annotations

import math

import numpy as np
import pytest

import dem_core as dc

RHO = 2500.0
R = 0.003
LAW = dc.ContactParameters(friction=0.5, collision_time_s=2e-4, restitution=0.5)


def _mass(r):
    return RHO * 4.0 / 3.0 * math.pi * r**3


def _pair_force(extra_far_particles):
    """Set-up force on one of two overlapping spheres in a box periodic along x."""
    overlap = 1e-5
    pos = [[0.01, 0.0, 0.0], [0.01 + 2 * R - overlap, 0.0, 0.0]]
    # distant particles stretch the bounding box along z, so the cell grid is coarsened
    pos += [[0.005 * k, 0.0, 5.0 + 10.0 * k] for k in range(extra_far_particles)]
    sim = dc.Simulation(
        radius_m=[R] * len(pos),
        density_kg_m3=RHO,
        positions_m=pos,
        contact_pp=LAW,
        contact_pw=LAW,
        gravity_m_s2=(0.0, 0.0, 0.0),
        periodic_m=[(0.0, 0.1), None, None],
    )
    return sim.array("force")[0], LAW.normal_stiffness(_mass(R) / 2) * overlap


@pytest.mark.parametrize("n_far", [0, 6, 12])
def test_periodic_pair_force_does_not_depend_on_distant_particles(n_far):
    """A coarsened grid must not leave a periodic axis with fewer than 3 cells (the stencil
    would visit one cell twice and list the pair twice or three times)."""
    f, expected = _pair_force(n_far)
    assert f[0] == pytest.approx(-expected, rel=1e-9)
    assert np.abs(f[1:]).max() < 1e-12


def _resting_force(walls, x0):
    """Set-up force and wall-contact count of one sphere pressed into the given walls."""
    sim = dc.Simulation(
        radius_m=[R],
        density_kg_m3=RHO,
        positions_m=[x0],
        contact_pp=LAW,
        contact_pw=LAW,
        walls=walls,
        gravity_m_s2=(0.0, 0.0, 0.0),
    )
    return sim.array("force")[0], sim.contacts().walls, sim


OVERLAP = 2e-5


def _kn():
    return LAW.normal_stiffness(_mass(R))


@pytest.mark.parametrize("offset", [0.0, 0.05 * R, -0.08 * R])
def test_sphere_on_seam_of_coplanar_panels_feels_one_contact(offset):
    """Two coplanar rectangles sharing an edge at x = 0: one floor, one contact.

    Off the seam (by less than ``sqrt(2 R overlap)``) the other panel's edge is within reach:
    it must not add a tilted edge contact either."""
    left = dc.rectangle((-0.05, 0.0, 0.0), (1, 0, 0), (0, 1, 0), 0.05, 0.05)
    right = dc.rectangle((0.05, 0.0, 0.0), (1, 0, 0), (0, 1, 0), 0.05, 0.05)
    f, n_walls, _ = _resting_force([left, right], (offset, 0.0, R - OVERLAP))
    assert f[2] == pytest.approx(_kn() * OVERLAP, rel=1e-9)
    assert abs(f[0]) < 1e-9 * f[2]
    assert n_walls == 1


def test_sphere_on_overlap_of_stacked_plates_touches_the_upper_one_only():
    """A slide gate under a fixed plate (overlap strip): the lower plate is shadowed."""
    plate = dc.Box(lo_m=(-0.1, -0.1, -0.006), hi_m=(0.01, 0.1, 0.0))
    gate = dc.Box(lo_m=(-0.01, -0.1, -0.012), hi_m=(0.1, 0.1, -0.000005))
    f, n_walls, _ = _resting_force([plate, gate], (0.0, 0.0, R - OVERLAP))
    assert f[2] == pytest.approx(_kn() * OVERLAP, rel=1e-9)
    assert n_walls == 1


def test_sphere_on_a_ridge_feels_one_contact():
    """A ridge (two panels at 90 degrees, the Christmas-tree apex): on the ridge and beside it."""
    a = dc.ConvexPolygon(
        vertices_m=((0, -0.05, 0), (0, 0.05, 0), (-0.05, 0.05, -0.05), (-0.05, -0.05, -0.05))
    )
    b = dc.ConvexPolygon(
        vertices_m=((0, 0.05, 0), (0, -0.05, 0), (0.05, -0.05, -0.05), (0.05, 0.05, -0.05))
    )
    f, n_walls, _ = _resting_force([a, b], (0.0, 0.0, R - OVERLAP))
    assert np.linalg.norm(f) == pytest.approx(_kn() * OVERLAP, rel=1e-9)
    assert n_walls == 1


def test_sphere_in_a_valley_keeps_both_contacts():
    """A concave corner (two hopper panels): two real contacts, each along its face normal."""
    s = 1.0 / math.sqrt(2.0)
    a = dc.ConvexPolygon(
        vertices_m=((0, -0.05, 0), (0, 0.05, 0), (-0.05, 0.05, 0.05), (-0.05, -0.05, 0.05))
    )
    b = dc.ConvexPolygon(
        vertices_m=((0, 0.05, 0), (0, -0.05, 0), (0.05, -0.05, 0.05), (0.05, 0.05, 0.05))
    )
    # centre on the bisector, (R - overlap) from each face
    z = (R - OVERLAP) / s
    f, n_walls, _ = _resting_force([a, b], (0.0, 0.0, z))
    assert n_walls == 2
    assert f[2] == pytest.approx(2 * _kn() * OVERLAP * s, rel=1e-9)
    assert abs(f[0]) < 1e-9 * f[2]

"""Gas drag on the solid: the gas pressure on the solid's mesh and the fluidisation check.

The drag of the interstitial gas on the bed per unit volume is ``-grad p_gas`` (the mixture
momentum balance of Jackson 2000, The Dynamics of Fluidized Particles, ch. 2); the solid solver
(:func:`fem_core.solid.solve_solid`) takes it as a body force from a gas solve on the same
mesh. Where its upward component reaches the bed weight the bed is fluidised.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from skfem import MeshTri

from fem_core.gas import GasResult

#: Standard gravity (m/s^2), as fem_core.solid.G_STANDARD.
G_STANDARD = 9.80665


def vertex_interpolator(mesh: MeshTri, values: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    """Linear interpolation of vertex values at points (2, ...); the nearest vertex outside.

    Boundary quadrature points can fall a round-off outside the triangulation.
    """
    from matplotlib.tri import LinearTriInterpolator, Triangulation
    from scipy.spatial import cKDTree

    interp = LinearTriInterpolator(Triangulation(mesh.p[0], mesh.p[1], mesh.t.T), values)
    tree = cKDTree(mesh.p.T)

    def at(x: np.ndarray) -> np.ndarray:
        pts = np.asarray(x, dtype=float).reshape(2, -1)
        out = np.ma.filled(interp(pts[0], pts[1]).astype(float), np.nan)
        bad = ~np.isfinite(out)
        if bad.any():
            out[bad] = values[tree.query(pts[:, bad].T)[1]]
        return out.reshape(np.shape(x)[1:])

    return at


def same_mesh_basis(gas: GasResult, mesh: MeshTri):
    """A P2 basis of the gas pressure at the solid's quadrature points (same mesh required)."""
    from skfem import Basis, ElementTriP2

    from fem_core.stokes import INTORDER

    same = gas.mesh.p.shape == mesh.p.shape and gas.mesh.t.shape == mesh.t.shape
    if not (same and np.array_equal(gas.mesh.t, mesh.t) and np.allclose(gas.mesh.p, mesh.p)):
        raise ValueError("the gas solve must use the solid's mesh (same domain and mesh options)")
    return Basis(mesh, ElementTriP2(), intorder=INTORDER)


def fluidised_fraction(
    gas: GasResult, bulk_density_kg_m3: float, gravity_m_s2: float = G_STANDARD
) -> tuple[float, float]:
    """Area fraction where the upward gas drag reaches the bed weight, and the largest ratio.

    The drag per bed volume is ``-grad p_gas``; the bed is fluidised where its upward component
    reaches the weight ``rho_b g`` (incipient fluidisation, Kunii & Levenspiel 1991, Fluidization
    Engineering, ch. 3). Returns ``(fraction, max(-dp/dz / (rho_b g)))``.
    """
    from skfem import Basis, ElementTriP2

    from fem_core.stokes import INTORDER

    basis = Basis(gas.mesh, ElementTriP2(), intorder=INTORDER)
    up = -np.asarray(basis.interpolate(gas.pressure).grad)[1]
    ratio = up / (bulk_density_kg_m3 * gravity_m_s2)
    dx = np.asarray(basis.dx)
    return float(np.sum(dx * (ratio >= 1.0)) / np.sum(dx)), float(ratio.max())

"""Post-processing of solid-flow results: point evaluation, descent profiles, fluxes through
levels, stagnant zones, residence-time distribution and VTU export.

Point location uses matplotlib's trapezoid-map triangle finder; the P2 velocity is evaluated
exactly from its nodal and edge coefficients in barycentric coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.tri import Triangulation

from fem_core.solid import SolidResult


class VelocityEvaluator:
    """Evaluate the P2 velocity of a :class:`SolidResult` at arbitrary points.

    Parameters
    ----------
    result : SolidResult
        The solution.
    """

    def __init__(self, result: SolidResult) -> None:
        mesh = result.mesh
        self._p = mesh.p
        self._t = mesh.t
        self._finder = Triangulation(mesh.p[0], mesh.p[1], mesh.t.T).get_trifinder()
        dofs = result.system.ub.element_dofs  # (12, ne): vertex 0..2 then edge 01, 12, 02
        self._coef = result.velocity[dofs]  # (12, ne)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Velocity (m/s) at ``points`` of shape (2, n); NaN outside the mesh. Shape (2, n)."""
        pts = np.asarray(points, dtype=float)
        tri = self._finder(pts[0], pts[1])
        out = np.full((2, pts.shape[1]), np.nan)
        inside = tri >= 0
        if not inside.any():
            return out
        e = tri[inside]
        v = self._p[:, self._t[:, e]]  # (2, 3, k)
        x, y = pts[0, inside], pts[1, inside]
        det = (v[0, 1] - v[0, 0]) * (v[1, 2] - v[1, 0]) - (v[0, 2] - v[0, 0]) * (v[1, 1] - v[1, 0])
        l1 = ((x - v[0, 0]) * (v[1, 2] - v[1, 0]) - (v[0, 2] - v[0, 0]) * (y - v[1, 0])) / det
        l2 = ((v[0, 1] - v[0, 0]) * (y - v[1, 0]) - (x - v[0, 0]) * (v[1, 1] - v[1, 0])) / det
        l0 = 1.0 - l1 - l2
        # P2 Lagrange shape functions: vertices l_i (2 l_i - 1), edge midpoints 4 l_i l_j.
        shape = np.array(
            [
                l0 * (2 * l0 - 1),
                l1 * (2 * l1 - 1),
                l2 * (2 * l2 - 1),
                4 * l0 * l1,
                4 * l1 * l2,
                4 * l0 * l2,
            ]
        )
        c = self._coef[:, e]
        out[0, inside] = np.sum(shape * c[0::2], axis=0)
        out[1, inside] = np.sum(shape * c[1::2], axis=0)
        return out


@dataclass(frozen=True)
class DescentProfile:
    """Descent velocity across one level, folded at x = 0.

    Attributes
    ----------
    name : str
        Level name.
    z_m : float
        Level height (m).
    x_m : ndarray
        Distance from the symmetry axis (m), the fixed grid.
    v_m_s : ndarray
        Downward velocity (m/s), median of the left and right halves (NaN inside holes).
    """

    name: str
    z_m: float
    x_m: np.ndarray
    v_m_s: np.ndarray


def descent_profile(
    evaluator: VelocityEvaluator, name: str, z_m: float, x_grid_m: np.ndarray
) -> DescentProfile:
    """Descent profile on a level, folded at the symmetry axis as the measurement is.

    Parameters
    ----------
    evaluator : VelocityEvaluator
        Field to sample.
    name : str
        Level name.
    z_m : float
        Level height (m).
    x_grid_m : ndarray
        Distances from the axis (m), >= 0; each is sampled at +x and -x.
    """
    x = np.asarray(x_grid_m, dtype=float)
    both = np.concatenate([x, -x])
    uz = evaluator(np.vstack([both, np.full_like(both, z_m)]))[1]
    halves = -np.vstack([uz[: x.size], uz[x.size :]])
    # The median of two values is their mean; a half inside a hole (NaN) leaves the other.
    right, left = halves
    folded = np.where(np.isnan(right), left, np.where(np.isnan(left), right, 0.5 * (left + right)))
    return DescentProfile(name=name, z_m=float(z_m), x_m=x, v_m_s=folded)


def level_flux(
    evaluator: VelocityEvaluator, z_m: float, x_min_m: float, x_max_m: float, n: int = 4000
) -> float:
    """Downward volume flux per unit depth through the horizontal line z (m^2/s).

    Midpoint rule on ``n`` intervals; points in holes or outside the mesh contribute nothing.
    """
    edges = np.linspace(x_min_m, x_max_m, n + 1)
    mid = 0.5 * (edges[1:] + edges[:-1])
    uz = evaluator(np.vstack([mid, np.full_like(mid, z_m)]))[1]
    return float(-np.nansum(uz) * (edges[1] - edges[0]))


def boundary_flux(result: SolidResult, tag: str) -> float:
    """Outward volume flux per unit depth through a tagged boundary (m^2/s), by facet quadrature."""
    from skfem import ElementTriP2, ElementVector, FacetBasis, Functional
    from skfem.helpers import dot

    fb = FacetBasis(
        result.mesh, ElementVector(ElementTriP2()), facets=result.mesh.boundaries[tag], intorder=4
    )

    @Functional
    def flux(w):
        return dot(w["u"], w.n)

    return float(flux.assemble(fb, u=fb.interpolate(result.velocity)))


def stagnant_fraction(result: SolidResult, threshold_m_s: float) -> float:
    """Area fraction (-) where the speed is below ``threshold_m_s`` (m/s), by quadrature."""
    ub = result.system.ub
    speed = np.sqrt(np.sum(np.asarray(ub.interpolate(result.velocity)) ** 2, axis=0))
    return float(np.sum(ub.dx * (speed < threshold_m_s)) / np.sum(ub.dx))


@dataclass(frozen=True)
class ResidenceTimes:
    """Residence-time distribution of material entering at the bed surface.

    Attributes
    ----------
    start_x_m : ndarray
        Start positions on the surface (m).
    times_s : ndarray
        Travel time to the outlet (s); ``inf`` for paths that did not arrive within the limit.
    weights : ndarray
        Flux weight of each start point (fraction of the surface inflow, sums to 1).
    mean_s : float
        Flux-weighted mean residence time of the arriving material (s).
    cv : float
        Flux-weighted coefficient of variation (-).
    arrived_fraction : float
        Flux fraction that reached the outlet within the time limit (-).
    """

    start_x_m: np.ndarray
    times_s: np.ndarray
    weights: np.ndarray
    mean_s: float
    cv: float
    arrived_fraction: float


def residence_times(
    result: SolidResult,
    z_top_m: float,
    x_min_m: float,
    x_max_m: float,
    z_outlet_m: float = 0.0,
    n_paths: int = 101,
    step_m: float | None = None,
    max_time_s: float = 1e5,
    max_steps: int = 20000,
) -> ResidenceTimes:
    """Trace material points from the bed surface to the outlet through the steady field.

    Each path starts half a step below the surface (the time for that half step is added),
    moves with second-order Runge-Kutta (Heun) steps of fixed length ``step_m`` (so slow zones
    take long steps in time), and stops where it crosses ``z_outlet_m`` (the last step is cut
    at the plane). Weights are the surface descent velocity times the spacing,
    so the mean is the flux-weighted mean residence time.

    Parameters
    ----------
    result : SolidResult
        Steady solution.
    z_top_m : float
        Bed surface height (m).
    x_min_m, x_max_m : float
        Surface extent (m); start points are spaced evenly strictly inside.
    z_outlet_m : float
        Outlet plane height (m).
    n_paths : int
        Number of paths.
    step_m : float, optional
        Path step length (m); default 1/200 of the surface height above the outlet.
    max_time_s : float
        Paths slower than this count as stagnant (s).
    max_steps : int
        Step limit per path.
    """
    ev = VelocityEvaluator(result)
    height = z_top_m - z_outlet_m
    ds = step_m if step_m is not None else height / 200.0  # 200 steps per shaft height
    x0 = x_min_m + (np.arange(n_paths) + 0.5) * (x_max_m - x_min_m) / n_paths
    pos = np.vstack([x0, np.full(n_paths, z_top_m - 0.5 * ds)])
    u0 = ev(pos)
    weights = np.maximum(-np.nan_to_num(u0[1]), 0.0)
    weights = weights / max(weights.sum(), 1e-300)
    # Time spent in the half step between the surface and the start points.
    speed0 = np.sqrt(np.sum(np.nan_to_num(u0) ** 2, axis=0))
    t = np.where(speed0 > 0.0, 0.5 * ds / np.maximum(speed0, 1e-300), 0.0)
    active = np.ones(n_paths, dtype=bool)
    done = np.zeros(n_paths, dtype=bool)
    speed_floor = ds / max_time_s  # slower than this cannot arrive in time
    for _ in range(max_steps):
        if not active.any():
            break
        p = pos[:, active]
        u1 = ev(p)
        s1 = np.sqrt(np.sum(u1**2, axis=0))
        dt = ds / np.maximum(s1, speed_floor)
        p_pred = p + u1 * dt
        u2 = ev(p_pred)
        # Leaving the mesh through the outlet: use the first stage only.
        u2 = np.where(np.isnan(u2), u1, u2)
        p_new = p + 0.5 * (u1 + u2) * dt
        idx = np.flatnonzero(active)
        arrived = p_new[1] < z_outlet_m
        # Arriving paths stop at the outlet plane: keep only the fraction of the last step
        # above it (linear in the step).
        drop = p[1] - p_new[1]
        share = np.where(arrived, (p[1] - z_outlet_m) / np.where(drop > 0, drop, 1.0), 1.0)
        t[idx] += dt * np.clip(share, 0.0, 1.0)
        pos[:, idx] = p_new
        lost = ~arrived & (np.isnan(u1).any(axis=0) | (s1 < speed_floor) | (t[idx] > max_time_s))
        done[idx[arrived]] = True
        active[idx[arrived | lost]] = False
    times = np.where(done, t, np.inf)
    arrived_w = weights[done]
    frac = float(arrived_w.sum())
    if frac > 0.0:
        wn = arrived_w / frac
        mean = float(np.sum(wn * times[done]))
        cv = float(np.sqrt(np.sum(wn * (times[done] - mean) ** 2)) / mean)
    else:
        mean, cv = float("inf"), float("nan")
    return ResidenceTimes(x0, times, weights, mean, cv, frac)


def export_vtu(result: SolidResult, path: str | Path) -> Path:
    """Write velocity (m/s) and pressure (Pa) at the mesh vertices to a VTU file (ParaView)."""
    import meshio

    ub = result.system.ub
    nodal = ub.nodal_dofs  # (2, n_vertices)
    velocity = np.zeros((result.mesh.p.shape[1], 3))
    velocity[:, 0] = result.velocity[nodal[0]]
    velocity[:, 1] = result.velocity[nodal[1]]
    points = np.zeros((result.mesh.p.shape[1], 3))
    points[:, :2] = result.mesh.p.T
    out = Path(path)
    meshio.write(
        out,
        meshio.Mesh(
            points,
            [("triangle", result.mesh.t.T)],
            point_data={"velocity_m_s": velocity, "pressure_Pa": result.pressure},
        ),
    )
    return out

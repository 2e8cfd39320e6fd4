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
        self._tree = None
        self._size = np.zeros(0)

    def __call__(self, points: np.ndarray, extrapolate: bool = False) -> np.ndarray:
        """Velocity (m/s) at ``points`` of shape (2, n); NaN outside the mesh. Shape (2, n).

        With ``extrapolate``, a point outside the mesh but within one element size of an
        element's centroid takes the nearest element's polynomial: the weakly imposed
        no-penetration lets a traced path graze a wall by a fraction of an element, and the
        extrapolated field carries it back along the wall instead of stopping it there.
        """
        pts = np.asarray(points, dtype=float)
        tri = self._finder(pts[0], pts[1])
        if extrapolate and (tri < 0).any():
            tri = tri.copy()
            out_idx = np.flatnonzero(tri < 0)
            dist, near = self._centroids().query(pts[:, out_idx].T)
            close = dist < self._size[near]
            tri[out_idx[close]] = near[close]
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

    def _centroids(self):  # noqa: ANN202 - a scipy cKDTree
        """KD-tree of the element centroids (built on first use) and the element sizes."""
        if self._tree is None:
            from scipy.spatial import cKDTree

            corners = self._p[:, self._t]  # (2, 3, ne)
            edges = np.roll(corners, -1, axis=1) - corners
            self._size = np.sqrt(np.max(np.sum(edges**2, axis=0), axis=0))
            self._tree = cKDTree(corners.mean(axis=1).T)
        return self._tree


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


def _shear_rate_of_stress(
    tau: np.ndarray, tau_y: np.ndarray, mu_p: float, m_p: float
) -> np.ndarray:
    """Invert ``tau = tau_y (1 - exp(-m_p g)) + mu_p g`` for the shear rate ``g`` >= 0 (1/s).

    The residual is increasing and concave in ``g``: Newton from ``g = 0`` increases
    monotonically to the root (each tangent lies above the curve, so no step overshoots).
    """
    g = np.zeros_like(tau)
    for _ in range(80):
        e = np.exp(-m_p * g)
        f = tau_y * (1.0 - e) + mu_p * g - tau
        g = np.maximum(g - f / (tau_y * m_p * e + mu_p), 0.0)
    return g


def front_plate_factor(
    pressure_Pa: np.ndarray,
    speed_m_s: np.ndarray,
    rheology,
    plate_friction_coefficient: float,
    gap_m: float,
    n_points: int = 24,
) -> np.ndarray:
    """Velocity of the layer at a plate over the depth-averaged velocity of a quasi-2D cell (-).

    Across the gap of width ``W`` between two plates, each carrying the Coulomb traction
    ``tau_w = mu_w p`` of the depth-averaged friction law, local equilibrium makes the shear
    stress linear in the distance from the mid-plane, ``tau(y) = tau_w 2 y / W`` (the stress
    distribution behind the depth-averaged Hele-Shaw friction term). The bulk rheology (here
    Bingham-Papanastasiou with the yield stress of the same pressure; the in-plane shear is
    neglected in the gap direction) gives the shear rate ``g(tau)``, the velocity drop from the
    mid-plane to a plate and so, with ``u`` the depth average,
    ``u_plate = u - (W / 2) int_0^1 xi g(xi tau_w) d xi``. Where ``mu_w`` is below
    ``sin(phi)`` the bed does not yield across the gap and slides along the plates almost as a
    plug (``u_plate`` close to ``u``); above it the bed shears next to the plates and the plate
    layer is slower. Clipped at 0 (a layer does not move backwards).

    Parameters
    ----------
    pressure_Pa : ndarray
        Mean pressure (Pa) at the points (negative values count as 0).
    speed_m_s : ndarray
        Depth-averaged speed (m/s) at the points, same shape.
    rheology : BinghamPapanastasiou
        Bulk rheology.
    plate_friction_coefficient : float
        Plate friction ``mu_w`` (-).
    gap_m : float
        Gap ``W`` between the plates (m).
    n_points : int
        Gauss-Legendre points across the half gap.
    """
    p = np.maximum(np.asarray(pressure_Pa, dtype=float), 0.0)
    speed = np.abs(np.asarray(speed_m_s, dtype=float))
    xi, w = np.polynomial.legendre.leggauss(n_points)
    xi, w = 0.5 * (xi + 1.0), 0.5 * w
    tau_y = rheology.yield_stress(p)
    tau_w = plate_friction_coefficient * p
    g = _shear_rate_of_stress(
        xi[:, None] * tau_w.ravel()[None],
        tau_y.ravel()[None],
        rheology.plastic_viscosity_Pa_s,
        rheology.papanastasiou_m_s,
    )
    drop = 0.5 * gap_m * np.sum(w[:, None] * xi[:, None] * g, axis=0).reshape(p.shape)
    safe = np.where(speed > 0.0, speed, 1.0)
    return np.where(speed > 0.0, np.maximum(1.0 - drop / safe, 0.0), 1.0)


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
    """Flux-weighted residence-time distribution of material entering at the bed surface.

    The distribution is that of the travel time ``t(F)`` with ``F`` the cumulative surface
    inflow, uniform on the part of the surface at least ``wall_margin_m`` from its ends: each
    path stands for a cell of the inflow (its weight) and starts at the cell's flux midpoint.

    Attributes
    ----------
    start_x_m : ndarray
        Start positions on the surface (m), increasing.
    times_s : ndarray
        Travel time to the outlet (s); ``inf`` for paths that did not arrive within the limit.
    weights : ndarray
        Flux weight of each path (its cell's fraction of the inflow between the margins, sums
        to 1).
    mean_s : float
        Flux-weighted mean residence time of the arriving material (s).
    cv : float
        Flux-weighted coefficient of variation of the arriving material (-).
    arrived_fraction : float
        Flux fraction that reached the outlet within the time limit (-).
    p10_s, p50_s, p90_s : float
        Flux-weighted quantiles of all the material (s): 10 %, 50 % and 90 % of the inflow
        leave before these times (``inf`` where more than that fraction did not arrive).
    wall_margin_m : float
        Distance from the surface ends inside which no path starts (m).
    excluded_fraction : float
        Fraction of the whole surface inflow inside the margins (-), not in the statistics.
    """

    start_x_m: np.ndarray
    times_s: np.ndarray
    weights: np.ndarray
    mean_s: float
    cv: float
    arrived_fraction: float
    p10_s: float = float("nan")
    p50_s: float = float("nan")
    p90_s: float = float("nan")
    wall_margin_m: float = 0.0
    excluded_fraction: float = 0.0

    def quantile(self, q: float | np.ndarray) -> np.ndarray:
        """Flux-weighted quantile(s) of the residence time (s) for fractions ``q`` in [0, 1].

        The cumulative distribution steps by each path's weight at its time; the quantile
        interpolates linearly between the cell midpoints of the sorted times (the weighted
        analogue of the usual sample quantile), ``inf`` beyond the arrived fraction.
        """
        return weighted_quantile(self.times_s, self.weights, q)


def weighted_quantile(values: np.ndarray, weights: np.ndarray, q: float | np.ndarray) -> np.ndarray:
    """Quantiles of a weighted sample; ``inf`` values count as never arriving.

    Parameters
    ----------
    values : ndarray, shape (n,)
        Sample values; ``inf`` allowed (they sort last).
    weights : ndarray, shape (n,)
        Non-negative weights, not all zero.
    q : float or ndarray
        Fractions in [0, 1].

    Returns
    -------
    ndarray
        Shape of ``q``: the value below which the fraction ``q`` of the weight lies, linear
        between the midpoints of the sorted cells; ``inf`` where ``q`` reaches into the weight
        of infinite values.
    """
    v = np.asarray(values, dtype=float)
    w = np.asarray(weights, dtype=float)
    qs = np.asarray(q, dtype=float)
    if v.shape != w.shape or v.ndim != 1 or v.size == 0:
        raise ValueError(f"values and weights must be equal 1-D arrays, got {v.shape}, {w.shape}")
    if np.any(w < 0.0) or not w.sum() > 0.0:
        raise ValueError("weights must be non-negative and not all zero")
    if np.any((qs < 0.0) | (qs > 1.0)):
        raise ValueError(f"quantile fractions must lie in [0, 1], got {q}")
    order = np.argsort(v, kind="stable")
    v, w = v[order], w[order] / w.sum()
    upper = np.cumsum(w)
    mid = upper - 0.5 * w
    finite = np.isfinite(v)
    out = np.interp(qs, mid[finite], v[finite]) if finite.any() else np.full(qs.shape, np.inf)
    # Beyond the last finite cell's upper edge the material has not arrived.
    reach = upper[finite][-1] if finite.any() else 0.0
    return np.where(qs > reach, np.inf, out)


def _surface_flux_cdf(
    ev: VelocityEvaluator, z_m: float, x_min_m: float, x_max_m: float, n: int = 4000
) -> tuple[np.ndarray, np.ndarray]:
    """Cumulative downward flux per unit depth across the surface (x grid, m^2/s), trapezoid."""
    x = np.linspace(x_min_m, x_max_m, n + 1)
    # Midpoints avoid evaluating exactly on a corner of the domain.
    xm = 0.5 * (x[1:] + x[:-1])
    v = np.maximum(-np.nan_to_num(ev(np.vstack([xm, np.full_like(xm, z_m)]))[1]), 0.0)
    return x, np.concatenate([[0.0], np.cumsum(v * np.diff(x))])


def _trace(
    ev: VelocityEvaluator,
    x0: np.ndarray,
    z_start_m: float,
    z_outlet_m: float,
    ds_max: float,
    tol_m: float,
    max_time_s: float,
    max_steps: int,
    stagnant_m_s: float = 0.0,
) -> np.ndarray:
    """Travel times (s) from ``(x0, z_start_m)`` to the outlet plane; ``inf`` if lost.

    Heun (explicit trapezoid) steps with an embedded Euler error estimate: the local position
    error ``|u2 - u1| dt / 2`` is held below ``tol_m`` by adapting the step length (at most
    ``ds_max``), and a step whose stage lands inside an internal or a wall is retried shorter.
    The last step is cut linearly at the outlet plane. A path whose speed falls below
    ``stagnant_m_s`` has entered stagnant material and stops, not arrived.
    """
    n = x0.size
    pos = np.vstack([x0, np.full(n, z_start_m)])
    t = np.zeros(n)
    ds = np.full(n, ds_max)
    u = ev(pos)
    active = ~np.isnan(u).any(axis=0)
    done = np.zeros(n, dtype=bool)
    speed_floor = ds_max / max_time_s  # slower than this cannot arrive in time
    ds_min = 1e-6 * tol_m
    for _ in range(max_steps):
        if not active.any():
            break
        idx = np.flatnonzero(active)
        p, u1, h = pos[:, idx], u[:, idx], ds[idx]
        s1 = np.sqrt(np.sum(u1**2, axis=0))
        dt = h / np.maximum(s1, speed_floor)
        p_pred = p + u1 * dt
        u2 = ev(p_pred, extrapolate=True)
        below = p_pred[1] < z_outlet_m
        # Leaving the mesh through the outlet: the first stage only (the step is cut there).
        u2 = np.where(np.isnan(u2) & below, u1, u2)
        blocked = np.isnan(u2).any(axis=0)
        err = 0.5 * dt * np.sqrt(np.sum(np.nan_to_num(u2 - u1) ** 2, axis=0))
        p_new = p + 0.5 * (u1 + np.nan_to_num(u2)) * dt
        u_new = ev(p_new, extrapolate=True)
        arrived = ~blocked & (p_new[1] < z_outlet_m)
        blocked |= ~arrived & np.isnan(u_new).any(axis=0)
        ok = ~blocked & (err <= tol_m)
        # Step control of a second-order pair: factor sqrt(tol / err), limited to [0.2, 2].
        grow = np.clip(0.9 * np.sqrt(tol_m / np.maximum(err, 1e-300)), 0.2, 2.0)
        ds[idx] = np.where(blocked, 0.25 * h, np.minimum(h * grow, ds_max))
        acc = idx[ok]
        drop = p[1, ok] - p_new[1, ok]
        share = np.where(arrived[ok], (p[1, ok] - z_outlet_m) / np.where(drop > 0, drop, 1.0), 1.0)
        t[acc] += dt[ok] * np.clip(share, 0.0, 1.0)
        pos[:, acc] = p_new[:, ok]
        u[:, acc] = u_new[:, ok]
        done[acc[arrived[ok]]] = True
        stuck = (ds[idx] < ds_min) | (s1 < max(speed_floor, stagnant_m_s))
        stuck[ok] |= t[acc] > max_time_s
        active[idx[(ok & arrived) | stuck]] = False
    return np.where(done, t, np.inf)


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
    wall_margin_m: float = 0.0,
    path_tol_m: float | None = None,
    refine_rtol: float = 0.05,
    refine_levels: int = 3,
    stagnant_speed_m_s: float = 0.0,
) -> ResidenceTimes:
    """Trace material points from the bed surface to the outlet through the steady field.

    The surface inflow between ``x_min_m + wall_margin_m`` and ``x_max_m - wall_margin_m`` is
    split into ``n_paths`` cells of equal flux (inverse of the cumulative surface descent), each
    traced from its flux midpoint just below the surface. Where the times of neighbouring cells
    differ by more than ``refine_rtol``, both cells are split in three (the middle third keeps
    its path), up to ``refine_levels`` times: the separatrices around internals and the slow
    wall layers, where ``t`` changes fast, are resolved without tracing everywhere finely. The
    statistics are those of the time of a uniformly chosen part of the inflow (cell weights):
    a midpoint rule in the cumulative flux, so they converge as ``n_paths`` grows.

    Why a margin: next to a wall the streamlines pass the slow zone above the hopper panel and
    the travel time diverges like a power of the distance from the wall; the flux-weighted
    variance then depends on how close to the wall the first path starts. A tracer of
    diameter ``d`` cannot start closer than ``d / 2`` to the wall, which is the cut-off a
    caller should pass.

    Why a stagnant speed: a path that grazes the nearly rigid cap on top of an internal creeps
    at the Papanastasiou regularisation's speed (about 1e-6 m/s) and takes
    thousands of seconds; a handful of such paths set several per cent of the variance, and
    how many are found depends on the sampling. Material slower than the run's stagnant-zone
    threshold (``stagnant_speed_m_s``) counts as stagnant, as it does in the stagnant fraction:
    it is left out of the arrived fraction, which bounds the times of those that arrive.

    Paths move with Heun steps of adaptive length (at most ``step_m``, local position error
    below ``path_tol_m``) and stop where they cross ``z_outlet_m`` (the last step is cut at the
    plane).

    Parameters
    ----------
    result : SolidResult
        Steady solution.
    z_top_m : float
        Bed surface height (m).
    x_min_m, x_max_m : float
        Surface extent (m).
    z_outlet_m : float
        Outlet plane height (m).
    n_paths : int
        Number of equal-flux cells before refinement, >= 1.
    step_m : float, optional
        Largest path step (m); default 1/200 of the surface height above the outlet.
    max_time_s : float
        Paths slower than this count as stagnant (s).
    max_steps : int
        Step limit per path.
    wall_margin_m : float
        No path starts closer than this to either end of the surface (m), >= 0.
    path_tol_m : float, optional
        Local position error per step (m); default 1e-4 of the surface height above the outlet.
    refine_rtol : float
        Relative time difference of neighbouring cells that triggers their refinement, > 0.
    refine_levels : int
        Largest number of refinements of a cell (each splits it in three), >= 0.
    stagnant_speed_m_s : float
        A path slower than this (m/s) anywhere has entered stagnant material: not arrived.

    Raises
    ------
    ValueError
        On a non-positive surface height, an empty surface after the margins, ``n_paths < 1``,
        non-positive tolerances or a surface without inflow.
    """
    height = z_top_m - z_outlet_m
    if not height > 0.0:
        raise ValueError(f"z_top_m = {z_top_m} m must lie above z_outlet_m = {z_outlet_m} m")
    if n_paths < 1:
        raise ValueError(f"n_paths must be at least 1, got {n_paths}")
    if wall_margin_m < 0.0 or not x_min_m + wall_margin_m < x_max_m - wall_margin_m:
        raise ValueError(
            f"wall_margin_m = {wall_margin_m} m must be >= 0 and leave part of the surface "
            f"[{x_min_m}, {x_max_m}] m"
        )
    if not stagnant_speed_m_s >= 0.0:
        raise ValueError(f"stagnant_speed_m_s must be >= 0, got {stagnant_speed_m_s}")
    if not refine_rtol > 0.0 or refine_levels < 0:
        raise ValueError(
            f"refine_rtol must be > 0 and refine_levels >= 0, got {refine_rtol}, {refine_levels}"
        )
    ds = step_m if step_m is not None else height / 200.0  # 200 steps per domain height
    tol = path_tol_m if path_tol_m is not None else 1e-4 * height
    if not (ds > 0.0 and tol > 0.0):
        raise ValueError(f"step_m and path_tol_m must be positive, got {ds}, {tol}")
    ev = VelocityEvaluator(result)
    # The surface itself may lie on the mesh boundary: start a hair below it.
    z0 = z_top_m - 1e-7 * height
    xs, cum = _surface_flux_cdf(ev, z0, x_min_m, x_max_m)
    total = cum[-1]
    if not total > 0.0:
        raise ValueError("no inflow through the surface: the field does not descend there")
    f_lo, f_hi = np.interp([x_min_m + wall_margin_m, x_max_m - wall_margin_m], xs, cum)
    if not f_hi > f_lo:
        raise ValueError("no inflow between the wall margins")

    def x_of(f: np.ndarray) -> np.ndarray:
        return np.interp(f, cum, xs)

    def times_of(f: np.ndarray) -> np.ndarray:
        x = x_of(f)
        t = _trace(ev, x, z0, z_outlet_m, ds, tol, max_time_s, max_steps, stagnant_speed_m_s)
        # The hair between the surface and the start point.
        v = -ev(np.vstack([x, np.full_like(x, z0)]))[1]
        return t + np.where(v > 0.0, (z_top_m - z0) / np.maximum(v, 1e-300), 0.0)

    edges = np.linspace(f_lo, f_hi, n_paths + 1)
    lo, hi = edges[:-1].copy(), edges[1:].copy()
    t = times_of(0.5 * (lo + hi))
    level = np.zeros(n_paths, dtype=int)
    for _ in range(refine_levels):
        big = np.abs(np.diff(np.log(np.where(np.isfinite(t), t, 1e300)))) > np.log1p(refine_rtol)
        split = np.zeros(t.size, dtype=bool)
        split[:-1] |= big
        split[1:] |= big
        split &= level < refine_levels
        if not split.any():
            break
        a, b = lo[split], hi[split]
        w3 = (b - a) / 3.0
        new_lo = np.concatenate([a, a + 2.0 * w3])
        new_hi = np.concatenate([a + w3, b])
        new_t = times_of(0.5 * (new_lo + new_hi))
        lo[split], hi[split] = a + w3, a + 2.0 * w3
        level[split] += 1
        new_level = np.concatenate([level[split], level[split]])
        lo, hi = np.concatenate([lo, new_lo]), np.concatenate([hi, new_hi])
        t, level = np.concatenate([t, new_t]), np.concatenate([level, new_level])
        order = np.argsort(lo)
        lo, hi, t, level = lo[order], hi[order], t[order], level[order]
    weights = (hi - lo) / (f_hi - f_lo)
    done = np.isfinite(t)
    frac = float(weights[done].sum())
    if frac > 0.0:
        wn = weights[done] / frac
        mean = float(np.sum(wn * t[done]))
        cv = float(np.sqrt(np.sum(wn * (t[done] - mean) ** 2)) / mean)
    else:
        mean, cv = float("inf"), float("nan")
    p10, p50, p90 = weighted_quantile(t, weights, np.array([0.1, 0.5, 0.9]))
    return ResidenceTimes(
        start_x_m=x_of(0.5 * (lo + hi)),
        times_s=t,
        weights=weights,
        mean_s=mean,
        cv=cv,
        arrived_fraction=frac,
        p10_s=float(p10),
        p50_s=float(p50),
        p90_s=float(p90),
        wall_margin_m=float(wall_margin_m),
        excluded_fraction=float(1.0 - (f_hi - f_lo) / total),
    )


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

"""Linear Stokes systems with variable viscosity and weak Navier-slip walls (Taylor-Hood P2/P1).

One :class:`StokesSystem` is built per mesh and boundary set; every Picard iteration of the
viscoplastic solver re-assembles only the viscosity-dependent blocks from precomputed
element tensors. The weak form (Stokes with the symmetric gradient):

    int 2 mu D(u):D(v) - p div v - q div u + c u.v  dx  +  (Nitsche terms on slip walls)
        = int f.v dx.

Slip walls (Navier 1823; weak imposition after Nitsche 1971 and, for slip, Urquiza, Garon &
Farinas 2014, J. Comput. Phys. 256:748, doi:10.1016/j.jcp.2013.09.023): no penetration
``u.n = 0`` is imposed with the symmetric Nitsche terms

    - int (n.sigma(u,p).n)(v.n) - int (n.sigma(v,q).n)(u.n) + int gamma mu_pen / h (u.n)(v.n),

and the tangential traction ``t.sigma.n = -(mu / beta) u.t`` enters as the Robin term
``int (mu / beta)(u.t)(v.t)``. ``beta = inf`` is free slip; ``beta = 0`` (no slip) switches the
tangential part to Nitsche as well. ``mu_pen`` is a fixed large viscosity (the solver passes
the zero-shear-rate viscosity at the largest yield pressure), not the local one, so that rigid
zones do not loosen the constraint.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from skfem import (
    Basis,
    BilinearForm,
    ElementTriP1,
    ElementTriP2,
    ElementVector,
    FacetBasis,
    LinearForm,
    MeshTri,
)
from skfem.helpers import dot, sym_grad

from fem_core.rheology import shear_rate, shear_rate_from_strain

#: Quadrature order: exact for P2 x P2 mass terms (degree 4) and the body force of smooth loads.
INTORDER = 4
#: Nitsche penalty constant gamma (-); 10 is safely above the inverse-inequality bound for P2.
NITSCHE_GAMMA = 10.0

#: Most GMRES iterations allowed with a reused factorisation before the matrix is refactorised.
REUSE_MAX_ITERATIONS = 20
#: A reuse attempt may cost at most this fraction of a fresh factorisation (in LU solves).
KRYLOV_BUDGET = 0.5


def _factorisation_to_solve_ratio(lu: spla.SuperLU) -> float:
    """Operations of the factorisation over those of one triangular solve pair [-].

    Eliminating column j costs about ``nnz(L[:, j]) x nnz(U[j, :])`` multiply-adds, a solve
    ``nnz(L) + nnz(U)``: a deterministic stand-in for the time ratio, so that how often a
    Picard sequence refactorises never depends on the load of the machine.
    """
    lc = np.diff(lu.L.tocsc().indptr).astype(float)
    ur = np.diff(lu.U.tocsr().indptr).astype(float)
    return float(lc @ ur) / float(lu.L.nnz + lu.U.nnz)


VectorField = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class SlipWall:
    """Navier slip with no penetration: ``t.sigma.n = -(mu / beta) u.t``.

    Parameters
    ----------
    slip_length_m : float
        beta (m): 0 is no slip, ``inf`` is free slip.
    viscosity : {"slip_layer", "bulk"}
        Which viscosity ``mu`` the slip law uses (for a viscoplastic solver; a Newtonian one
        ignores it). ``"bulk"``: the apparent viscosity of the bulk shear rate at the wall.
        ``"slip_layer"``: the apparent viscosity at the shear rate ``|u.t| / beta`` of a slip
        layer of thickness beta, so the wall traction is
        ``tau_y (1 - exp(-m_p |u_t| / beta)) + mu_p |u_t| / beta``, bounded by the yield
        stress: a regularised Coulomb wall with friction ``sin(phi)`` plus a viscous part.
        With ``"bulk"`` the near-rigid zones (apparent viscosity ``tau_y m_p``) make the wall
        traction unbounded and the walls hang the bed in tension. ``"coulomb"``: Coulomb wall
        friction with its own coefficient, traction
        ``mu_w sigma_n (1 - exp(-m_p |u_t| / beta))`` against the slip, ``sigma_n`` the
        (clipped) normal stress at the wall; ``beta`` is then only the regularisation length.
    friction_coefficient : float, optional
        Wall friction coefficient ``mu_w = tan(phi_w)`` (-), >= 0; required with ``"coulomb"``.
    """

    slip_length_m: float
    viscosity: str = "slip_layer"
    friction_coefficient: float | None = None

    VISCOSITIES: ClassVar[tuple[str, ...]] = ("slip_layer", "bulk", "coulomb")

    def __post_init__(self) -> None:
        if not self.slip_length_m >= 0.0:
            raise ValueError("slip_length_m must be >= 0 (inf for free slip)")
        if self.viscosity not in self.VISCOSITIES:
            raise ValueError(f"viscosity must be one of {self.VISCOSITIES}, got {self.viscosity!r}")
        if self.viscosity == "coulomb":
            mu_w = self.friction_coefficient
            if mu_w is None or not 0.0 <= mu_w < np.inf:
                raise ValueError("a Coulomb wall needs a finite friction_coefficient >= 0")
            if not 0.0 < self.slip_length_m < np.inf:
                raise ValueError("a Coulomb wall needs a finite regularisation length > 0")
        elif self.friction_coefficient is not None:
            raise ValueError("friction_coefficient is used by viscosity='coulomb' only")


@dataclass(frozen=True)
class VelocityBC:
    """Strong Dirichlet condition on velocity components.

    Parameters
    ----------
    value : callable
        ``value(x) -> (2, n)`` velocity (m/s) at points ``x`` of shape (2, n).
    components : tuple of int
        Which components are fixed (0 = x, 1 = z); the others stay natural (traction free).
    """

    value: VectorField
    components: tuple[int, ...] = (0, 1)


BoundaryCondition = SlipWall | VelocityBC
"""Boundaries without a condition are traction free (``sigma n = 0``)."""


class StokesSystem:
    """Assembler and solver of one linear Stokes problem family on a fixed mesh.

    Parameters
    ----------
    mesh : skfem.MeshTri
        Mesh with named boundaries.
    conditions : mapping of str to BoundaryCondition
        Condition per boundary tag; untagged or unlisted boundaries are traction free.
    body_force : callable or ndarray
        ``f(x) -> (2, ...)`` body force per volume (N/m^3) at quadrature points, or its values
        at the velocity basis' quadrature points, shape (2, nelems, nqp) (e.g. a gas drag).
    pin_pressure : bool
        Add the constraint ``int p dx = 0`` (needed when no boundary is traction free).
    """

    def __init__(
        self,
        mesh: MeshTri,
        conditions: Mapping[str, BoundaryCondition],
        body_force: VectorField | np.ndarray,
        pin_pressure: bool = False,
    ) -> None:
        self.mesh = mesh
        self.ub = Basis(mesh, ElementVector(ElementTriP2()), intorder=INTORDER)
        self.pb = Basis(mesh, ElementTriP1(), quadrature=self.ub.quadrature)
        self.nu, self.np_ = self.ub.N, self.pb.N
        self.pin_pressure = pin_pressure
        self.ndofs = self.nu + self.np_ + (1 if pin_pressure else 0)

        missing = [tag for tag in conditions if tag not in mesh.boundaries]
        if missing:
            raise KeyError(f"boundary tags {missing} not in the mesh ({list(mesh.boundaries)})")

        # Element tensors for the viscous and the mass block (see assemble()).
        nbf = len(self.ub.basis)
        dx = self.ub.dx  # (nelems, nqp) quadrature weights times Jacobian
        self.sym = np.empty((nbf, 3) + dx.shape)  # strain components xx, zz, xz of each function
        val = np.empty((nbf, 2) + dx.shape)
        for i, (phi,) in enumerate(self.ub.basis):
            g = phi.grad
            self.sym[i, 0] = g[0, 0]
            self.sym[i, 1] = g[1, 1]
            self.sym[i, 2] = 0.5 * (g[0, 1] + g[1, 0])
            val[i] = np.asarray(phi)
        # D:D = e_xx^2 + e_zz^2 + 2 e_xz^2, times 2 for the 2 mu D:D form.
        weight = np.array([2.0, 2.0, 4.0])[:, None, None] * dx[None]
        ne, nq = dx.shape
        self._tvis = np.ascontiguousarray(
            (self.sym * np.sqrt(weight)[None]).transpose(2, 0, 1, 3).reshape(ne, nbf, 3 * nq)
        )
        self._tmass = np.ascontiguousarray(
            (val * np.sqrt(dx)[None, None]).transpose(2, 0, 1, 3).reshape(ne, nbf, 2 * nq)
        )
        dofs = self.ub.element_dofs  # (nbf, nelems)
        self._rows = np.broadcast_to(dofs.T[:, :, None], (ne, nbf, nbf)).ravel()
        self._cols = np.broadcast_to(dofs.T[:, None, :], (ne, nbf, nbf)).ravel()

        @BilinearForm
        def divergence(u, q, w):
            return -q * (u.grad[0, 0] + u.grad[1, 1])

        self._b = divergence.assemble(self.ub, self.pb).tocsr()  # (np, nu)

        if callable(body_force):
            force = body_force
        else:
            values = np.asarray(body_force, dtype=float)
            want = (2,) + self.ub.dx.shape
            if values.shape != want:
                raise ValueError(f"body_force values need shape {want}, got {values.shape}")

            def force(x):
                return values

        @LinearForm
        def load(v, w):
            return dot(force(w.x), v)

        self.rhs_u = load.assemble(self.ub)

        # Slip walls: one facet-basis pair per tag (beta is constant per tag).
        self.slip = {}
        self.slip_laws: dict[str, str] = {}
        self.wall_friction: dict[str, float | None] = {}
        self._facet: dict[str, _FacetTensors] = {}
        for tag, bc in conditions.items():
            if isinstance(bc, SlipWall) and mesh.boundaries[tag].size:
                fu = FacetBasis(
                    mesh,
                    ElementVector(ElementTriP2()),
                    facets=mesh.boundaries[tag],
                    intorder=INTORDER,
                )
                fp = FacetBasis(
                    mesh, ElementTriP1(), facets=mesh.boundaries[tag], quadrature=fu.quadrature
                )
                self.slip[tag] = (bc.slip_length_m, fu, fp, self._coupling(fu, fp))
                self.slip_laws[tag] = bc.viscosity
                self.wall_friction[tag] = bc.friction_coefficient
                self._facet[tag] = _FacetTensors(fu)

        self._bt_total = self._b.T.tocsr()
        for _beta, _fu, _fp, pv in self.slip.values():
            self._bt_total = self._bt_total + pv

        # Dirichlet dofs and values.
        fixed, values = [], []
        for tag, bc in conditions.items():
            if isinstance(bc, VelocityBC):
                d = self.ub.get_dofs(mesh.boundaries[tag])
                for c in bc.components:
                    idx = d.all([f"u^{c + 1}"])
                    fixed.append(idx)
                    values.append(np.asarray(bc.value(self.ub.doflocs[:, idx]))[c])
        if fixed:
            idx = np.concatenate(fixed)
            val_ = np.concatenate(values)
            # Later conditions win at shared corner dofs; keep one value per dof.
            uniq, last = np.unique(idx[::-1], return_index=True)
            self.fixed = uniq
            self.fixed_values = val_[::-1][last]
        else:
            self.fixed = np.zeros(0, dtype=np.int64)
            self.fixed_values = np.zeros(0)
        self.free = np.setdiff1d(np.arange(self.ndofs), self.fixed)
        self._pattern: _Pattern | None = None
        self._lu: spla.SuperLU | None = None
        self._krylov_limit = REUSE_MAX_ITERATIONS
        self._last: np.ndarray | None = None
        self.factorisations = 0
        self.krylov_iterations = 0

        if pin_pressure:

            @LinearForm
            def mean(q, w):
                return q

            self._pin = mean.assemble(self.pb)

    @staticmethod
    def _coupling(fu: FacetBasis, fp: FacetBasis) -> sp.csr_matrix:
        """The pressure part of the Nitsche terms, ``int p (v.n) ds`` (rows u, columns p)."""

        @BilinearForm
        def pv(p, v, w):
            return p * dot(v, w.n)

        return pv.assemble(fp, fu).tocsr()

    # ----------------------------------------------------------------------------------
    def velocity_gradient(self, u: np.ndarray) -> np.ndarray:
        """Strain-rate components ``(e_xx, e_zz, e_xz)`` at quadrature points, (3, ne, nq)."""
        coef = u[self.ub.element_dofs]  # (nbf, ne)
        return np.einsum("ie,iceq->ceq", coef, self.sym)

    def slip_speed(self, tag: str, u: np.ndarray) -> np.ndarray:
        """Tangential velocity magnitude ``|u.t|`` (m/s) at the facet quadrature points."""
        fu = self.slip[tag][1]
        v = np.asarray(fu.interpolate(u))
        n = np.asarray(fu.normals)
        return np.abs(v[1] * n[0] - v[0] * n[1])

    def facet_shear_rate(self, tag: str, u: np.ndarray) -> np.ndarray:
        """Shear rate ``sqrt(2 D:D)`` (1/s) at the facet quadrature points of a slip tag."""
        return shear_rate(self.slip[tag][1].interpolate(u).grad)

    def assemble(
        self,
        mu: np.ndarray,
        mu_facets: Mapping[str, np.ndarray],
        friction: np.ndarray | None = None,
        penalty_viscosity: float | None = None,
        slip_viscosity: Mapping[str, np.ndarray] | None = None,
    ) -> sp.csr_matrix:
        """Assemble the full saddle-point matrix.

        Parameters
        ----------
        mu : ndarray, shape (nelems, nqp)
            Viscosity at the element quadrature points (Pa s).
        mu_facets : mapping of str to ndarray, shape (nfacets, nqp_facet)
            Viscosity at the facet quadrature points of each slip tag (Pa s).
        friction : ndarray, shape (nelems, nqp), optional
            Coefficient c of a linear drag ``c u`` (Pa s / m^2), e.g. the plate friction.
        penalty_viscosity : float, optional
            Fixed viscosity scaling the Nitsche penalty (Pa s); default the largest of ``mu``.
            Keeping it fixed across a nonlinear iteration keeps the Newton Jacobian exact.
        slip_viscosity : mapping of str to ndarray, optional
            Viscosity of the Navier (Robin) term per slip tag (Pa s), when it differs from the
            bulk viscosity at the wall that the Nitsche consistency terms use.
        """
        # The tensors' last axis runs over (component, quadrature point): tile mu to match.
        tw = self._tvis * np.tile(mu, (1, 3))[:, None, :]
        ke = np.matmul(tw, self._tvis.transpose(0, 2, 1))
        if friction is not None:
            tm = self._tmass * np.tile(friction, (1, 2))[:, None, :]
            ke = ke + np.matmul(tm, self._tmass.transpose(0, 2, 1))
        mu_pen = float(mu.max()) if penalty_viscosity is None else float(penalty_viscosity)
        data, rows, cols = [ke.ravel()], [self._rows], [self._cols]
        for tag, (beta, _fu, _fp, _pv) in self.slip.items():
            ft = self._facet[tag]
            mu_s = None if slip_viscosity is None else slip_viscosity[tag]
            data.append(ft.nitsche(mu_facets[tag], mu_pen, beta, mu_s).ravel())
            rows.append(ft.rows)
            cols.append(ft.cols)
        if self._pattern is None:
            self._pattern = _Pattern(self, np.concatenate(rows), np.concatenate(cols))
        return self._pattern.matrix(np.concatenate(data))

    def _constant_blocks(self) -> sp.coo_matrix:
        """The viscosity-independent part of the saddle-point matrix (pressure coupling)."""
        bt = self._bt_total  # -(p, div v) + int p v.n
        blocks = [[sp.csr_matrix((self.nu, self.nu)), bt], [bt.T, None]]
        if self.pin_pressure:
            pin = sp.csr_matrix(self._pin[None, :])
            blocks = [
                [sp.csr_matrix((self.nu, self.nu)), bt, None],
                [bt.T, None, pin.T],
                [None, pin, None],
            ]
        return sp.bmat(blocks, format="coo")

    def newton_term(self, tangent: np.ndarray, strain: np.ndarray) -> sp.csr_matrix:
        """The shear-thinning part of the Newton Jacobian of ``int 2 mu(gamma_dot) D(u):D(v)``.

        ``d/du [2 mu D(u)] = 2 mu D(du) + 4 (mu'(gd) gd) (N:D(du)) N`` with ``N = D(u) / gd``.

        Parameters
        ----------
        tangent : ndarray, shape (nelems, nqp)
            ``mu'(gamma_dot) * gamma_dot`` (Pa s), <= 0 for a shear-thinning law.
        strain : ndarray, shape (3, nelems, nqp)
            Strain-rate components ``(e_xx, e_zz, e_xz)`` of the current iterate (1/s).

        Returns
        -------
        scipy.sparse.csr_matrix, shape (ndofs, ndofs)
        """
        gd = shear_rate_from_strain(strain)
        unit = strain / np.maximum(gd, 1e-300)[None]
        weights = np.array([1.0, 1.0, 2.0])  # D:E = e_xx E_xx + e_zz E_zz + 2 e_xz E_xz
        s = np.einsum("c,ceq,iceq->eiq", weights, unit, self.sym)  # (ne, nbf, nq)
        coef = 4.0 * tangent * self.ub.dx
        ke = np.matmul(s * coef[:, None, :], s.transpose(0, 2, 1))
        k = sp.coo_matrix(
            (ke.ravel(), (self._rows, self._cols)), shape=(self.ndofs, self.ndofs)
        ).tocsr()
        return k

    def facet_newton_term(self, tag: str, u: np.ndarray, tangent: np.ndarray) -> sp.csr_matrix:
        """Jacobian of the slip-wall terms through their dependence on the wall viscosity.

        The Nitsche and Robin terms are linear in ``mu_f``; with ``mu_f = mu(gamma_dot(u))``
        their derivative is ``(d mu_f / du)[du] * T(u; v)`` where ``T`` is the wall form with
        unit viscosity and ``d mu_f = 2 (mu' gd / gd) (N : D(du))``, ``N = D(u) / gd``.

        Parameters
        ----------
        tag : str
            Slip tag.
        u : ndarray
            Current velocity coefficients (m/s).
        tangent : ndarray, shape (nfacets, nqp)
            ``mu'(gd) gd`` at the facet quadrature points (Pa s).
        """
        beta, fu, _fp, _ = self.slip[tag]
        ft = self._facet[tag]
        ke = ft.newton(u, tangent, beta)
        return sp.coo_matrix(
            (ke.ravel(), (ft.rows, ft.cols)), shape=(self.ndofs, self.ndofs)
        ).tocsr()

    def facet_newton_reference(self, tag: str, u: np.ndarray, tangent: np.ndarray) -> sp.csr_matrix:
        """Plain scikit-fem form of :meth:`facet_newton_term` (slow; the tests' reference)."""
        beta, fu, _fp, _ = self.slip[tag]
        no_slip = beta == 0.0
        robin = 0.0 if (np.isinf(beta) or no_slip) else 1.0 / beta
        field = fu.interpolate(u)
        g = field.grad
        strain = 0.5 * (g + g.transpose(1, 0, 2, 3))
        gd = shear_rate_from_strain((strain[0, 0], strain[1, 1], strain[0, 1]))
        safe = np.maximum(gd, 1e-300)
        unit = strain / safe[None, None]
        cprime = 2.0 * tangent / safe

        @BilinearForm
        def form(du, v, w):
            n = w.n
            t = np.array([-n[1], n[0]])
            dmu = w["cp"] * np.einsum("ij...,ij...->...", w["nn"], sym_grad(du))
            uu = w["uu"]
            su = _mul(w["ss"], n)
            out = -2.0 * (dot(su, n) * dot(v, n) + dot(_mul(sym_grad(v), n), n) * dot(uu, n))
            if no_slip:
                out = out - 2.0 * (
                    dot(su, t) * dot(v, t) + dot(_mul(sym_grad(v), n), t) * dot(uu, t)
                )
            elif robin:
                out = out + robin * dot(uu, t) * dot(v, t)
            return dmu * out

        k = form.assemble(fu, cp=cprime, nn=unit, uu=np.asarray(field), ss=strain).tocoo()
        return sp.coo_matrix((k.data, (k.row, k.col)), shape=(self.ndofs, self.ndofs)).tocsr()

    @staticmethod
    def nitsche_reference(
        fu: FacetBasis, mu_f: np.ndarray, mu_pen: float, beta: float
    ) -> sp.csr_matrix:
        """Plain scikit-fem form of the slip-wall terms (slow; the tests' reference)."""
        free_slip = np.isinf(beta)
        no_slip = beta == 0.0
        robin = 0.0 if (free_slip or no_slip) else 1.0 / beta

        @BilinearForm
        def form(u, v, w):
            n = w.n
            t = np.array([-n[1], n[0]])
            mu_ = w["mu"]
            un, vn = dot(u, n), dot(v, n)
            su = 2.0 * mu_ * dot(_mul(sym_grad(u), n), n)
            sv = 2.0 * mu_ * dot(_mul(sym_grad(v), n), n)
            pen = NITSCHE_GAMMA * mu_pen / w.h
            out = -su * vn - sv * un + pen * un * vn
            ut, vt = dot(u, t), dot(v, t)
            if no_slip:
                tu = 2.0 * mu_ * dot(_mul(sym_grad(u), n), t)
                tv = 2.0 * mu_ * dot(_mul(sym_grad(v), n), t)
                out = out - tu * vt - tv * ut + pen * ut * vt
            elif robin:
                out = out + robin * mu_ * ut * vt
            return out

        return form.assemble(fu, mu=mu_f).tocsr()

    def solve(
        self, matrix: sp.spmatrix, rhs: np.ndarray, reuse: bool = False, rtol: float = 1e-10
    ) -> np.ndarray:
        """Solve with the Dirichlet values condensed out (SuperLU, see :func:`factorise`).

        With ``reuse`` the last factorisation preconditions GMRES on the new matrix (a Picard
        sequence changes the matrix little from one iteration to the next); the matrix is
        refactorised when GMRES does not reach the relative residual ``rtol`` within a budget
        of iterations worth :data:`KRYLOV_BUDGET` factorisations (in LU solves of this
        system, at most :data:`REUSE_MAX_ITERATIONS`). ``self.factorisations`` and
        ``self.krylov_iterations`` count the work.
        """
        x = np.zeros(self.ndofs)
        x[self.fixed] = self.fixed_values
        pattern = self._pattern
        if pattern is not None and pattern.owns(matrix):
            aff, b = pattern.condense(matrix, rhs)
        else:
            a = matrix.tocsc()
            b = (rhs - a[:, self.fixed] @ self.fixed_values)[self.free]
            aff = a[self.free][:, self.free].tocsc()
        if reuse and self._lu is not None and self._lu.shape == aff.shape:
            sol = self._krylov(aff, b, rtol)
            if sol is not None:
                x[self.free] = sol
                self._last = sol
                return x
        self._lu = factorise(aff)
        sol = self._lu.solve(b)
        if not _small_residual(aff, sol, b):
            self._lu = factorise(aff, symmetric=False)
            sol = self._lu.solve(b)
        self.factorisations += 1
        # Krylov budget: iterations that cost a fraction of one factorisation, from operation
        # counts of the factors (not from timings: the result must not depend on the load)
        ratio = _factorisation_to_solve_ratio(self._lu)
        self._krylov_limit = int(np.clip(KRYLOV_BUDGET * ratio, 2, REUSE_MAX_ITERATIONS))
        self._last = sol
        x[self.free] = sol
        return x

    def _krylov(self, aff: sp.csc_matrix, b: np.ndarray, rtol: float) -> np.ndarray | None:
        """Right-preconditioned GMRES with the stored LU; None if it does not converge."""
        lu = self._lu
        # Solve A M^-1 z = b, x = M^-1 z, so the residual GMRES sees is the true one.
        op = spla.LinearOperator(aff.shape, matvec=lambda z: aff @ lu.solve(z), dtype=float)
        z0 = aff @ self._last if self._last is not None else None
        count = [0]

        def tick(_):
            count[0] += 1

        z, info = spla.gmres(
            op,
            b,
            x0=z0,
            rtol=rtol,
            atol=0.0,
            restart=self._krylov_limit,
            maxiter=1,
            callback=tick,
            callback_type="pr_norm",
        )
        self.krylov_iterations += count[0]
        if info != 0:
            return None
        return lu.solve(z)

    def full_rhs(self) -> np.ndarray:
        """Right-hand side of the whole system (body force only)."""
        b = np.zeros(self.ndofs)
        b[: self.nu] = self.rhs_u
        return b


class _Pattern:
    """Fixed sparsity of a :class:`StokesSystem` matrix, for assembly without sorting.

    Every Picard iteration assembles the same (row, column) entries with new values: the
    entries are mapped once to the data array of the CSC matrix (duplicates summed by
    ``bincount``) and to that of its free-free block, and the coupling of the free rows to the
    Dirichlet values is kept as a separate sparse product for the right-hand side.
    """

    def __init__(self, system: StokesSystem, rows: np.ndarray, cols: np.ndarray) -> None:
        n = system.ndofs
        const = system._constant_blocks()
        all_r = np.concatenate([rows, const.row])
        all_c = np.concatenate([cols, const.col])
        keys = all_c.astype(np.int64) * n + all_r  # column-major: CSC order after sorting
        uniq, inverse = np.unique(keys, return_inverse=True)
        self.n_var = rows.size
        self.inverse = inverse[: self.n_var]
        self.nnz = uniq.size
        self.const = np.bincount(inverse[self.n_var :], weights=const.data, minlength=self.nnz)
        r, c = uniq % n, uniq // n
        self.indices = r.astype(np.int32)
        self.indptr = np.concatenate([[0], np.cumsum(np.bincount(c, minlength=n))]).astype(np.int32)
        self.shape = (n, n)
        is_free = np.ones(n, dtype=bool)
        is_free[system.fixed] = False
        new = np.full(n, -1, dtype=np.int64)
        new[system.free] = np.arange(system.free.size)
        keep = is_free[r] & is_free[c]
        self.keep = np.flatnonzero(keep)
        nf = system.free.size
        self.f_indices = new[r[keep]].astype(np.int32)
        self.f_indptr = np.concatenate(
            [[0], np.cumsum(np.bincount(new[c[keep]], minlength=nf))]
        ).astype(np.int32)
        self.f_shape = (nf, nf)
        # Free rows x fixed columns: the Dirichlet values enter the right-hand side.
        cpl = np.flatnonzero(is_free[r] & ~is_free[c])
        self.cpl = cpl
        fixed_pos = np.full(n, -1, dtype=np.int64)
        fixed_pos[system.fixed] = np.arange(system.fixed.size)
        self.cpl_rows = new[r[cpl]]
        self.cpl_vals = system.fixed_values[fixed_pos[c[cpl]]]
        self.free = system.free
        self._last: sp.csc_matrix | None = None

    def matrix(self, values: np.ndarray) -> sp.csc_matrix:
        """The CSC matrix of this pattern with the variable entries ``values``."""
        data = np.bincount(self.inverse, weights=values, minlength=self.nnz) + self.const
        m = sp.csc_matrix((data, self.indices, self.indptr), shape=self.shape)
        self._last = m
        return m

    def owns(self, matrix: sp.spmatrix) -> bool:
        """Whether ``matrix`` is the last one this pattern assembled (and unchanged in shape)."""
        return matrix is self._last and matrix.nnz == self.nnz

    def condense(self, matrix: sp.csc_matrix, rhs: np.ndarray) -> tuple[sp.csc_matrix, np.ndarray]:
        """Free-free block and the right-hand side with the Dirichlet values moved over."""
        data = matrix.data
        aff = sp.csc_matrix((data[self.keep], self.f_indices, self.f_indptr), shape=self.f_shape)
        b = rhs[self.free] - np.bincount(
            self.cpl_rows, weights=data[self.cpl] * self.cpl_vals, minlength=self.f_shape[0]
        )
        return aff, b


#: Relative residual above which a symmetric-mode factorisation is redone with partial pivoting.
SYMMETRIC_MODE_RESIDUAL = 1e-4


def factorise(matrix: sp.csc_matrix, symmetric: bool = True) -> spla.SuperLU:
    """SuperLU factorisation of a (structurally symmetric) Stokes matrix.

    ``symmetric``: minimum-degree ordering on ``A^T + A`` with diagonal pivots preferred
    (SuperLU's symmetric mode, ``diag_pivot_thresh = 0``; a zero pivot of the pressure block
    still falls back to the largest entry of its column): on Taylor-Hood systems less than
    half the fill-in of COLAMD with partial pivoting, and a 2-3x faster factorisation.
    ``symmetric=False`` is the COLAMD / partial pivoting fallback used when the
    symmetric-mode solve leaves a residual above :data:`SYMMETRIC_MODE_RESIDUAL`.
    """
    if symmetric:
        return spla.splu(matrix, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0)
    return spla.splu(matrix, permc_spec="COLAMD")


def _small_residual(a: sp.spmatrix, x: np.ndarray, b: np.ndarray) -> bool:
    res = np.linalg.norm(a @ x - b)
    return bool(np.isfinite(res) and res <= SYMMETRIC_MODE_RESIDUAL * np.linalg.norm(b))


class _FacetTensors:
    """Precomputed facet quantities of one slip tag for fast assembly of the wall terms.

    Per facet quadrature point and local basis function ``i`` (the 12 P2 vector functions of
    the adjacent element): ``vn = phi.n``, ``vt = phi.t``, ``snn = n.D(phi).n``,
    ``snt = t.D(phi).n``; the local matrices are then batched outer products.
    """

    def __init__(self, fu: FacetBasis) -> None:
        n = np.asarray(fu.normals)  # (2, nf, nq)
        t = np.array([-n[1], n[0]])
        self.dx = np.asarray(fu.dx)  # (nf, nq)
        self.h = _facet_h(fu)
        nb = len(fu.basis)
        shape = (nb,) + self.dx.shape
        self.vn, self.vt = np.empty(shape), np.empty(shape)
        self.snn, self.snt = np.empty(shape), np.empty(shape)
        self.sym = np.empty((nb, 2, 2) + self.dx.shape)
        for i, (phi,) in enumerate(fu.basis):
            v = np.asarray(phi)
            g = phi.grad
            d = 0.5 * (g + g.transpose(1, 0, 2, 3))
            self.sym[i] = d
            dn = np.einsum("ijfq,jfq->ifq", d, n)
            self.vn[i] = np.sum(v * n, axis=0)
            self.vt[i] = np.sum(v * t, axis=0)
            self.snn[i] = np.sum(dn * n, axis=0)
            self.snt[i] = np.sum(dn * t, axis=0)
        self.n, self.t = n, t
        self.fu = fu
        dofs = fu.element_dofs  # (nb, nf)
        nf = dofs.shape[1]
        self.rows = np.broadcast_to(dofs.T[:, :, None], (nf, nb, nb)).ravel()
        self.cols = np.broadcast_to(dofs.T[:, None, :], (nf, nb, nb)).ravel()

    def nitsche(
        self, mu_f: np.ndarray, mu_pen: float, beta: float, mu_slip: np.ndarray | None = None
    ) -> np.ndarray:
        """Local matrices (nf, 12, 12) of the Nitsche and Robin wall terms (rows test).

        ``mu_slip`` (default ``mu_f``) is the viscosity of the Robin (slip) term only.
        """
        pen = NITSCHE_GAMMA * mu_pen / self.h
        w = self.dx
        two_mu = 2.0 * mu_f * w
        ke = -np.einsum("fq,ifq,jfq->fij", two_mu, self.vn, self.snn)
        ke = ke + ke.transpose(0, 2, 1)
        ke += np.einsum("fq,ifq,jfq->fij", pen * w, self.vn, self.vn)
        if beta == 0.0:
            kt = -np.einsum("fq,ifq,jfq->fij", two_mu, self.vt, self.snt)
            ke += kt + kt.transpose(0, 2, 1)
            ke += np.einsum("fq,ifq,jfq->fij", pen * w, self.vt, self.vt)
        elif not np.isinf(beta):
            robin = mu_f if mu_slip is None else mu_slip
            ke += np.einsum("fq,ifq,jfq->fij", robin * w / beta, self.vt, self.vt)
        return ke

    def newton(self, u: np.ndarray, tangent: np.ndarray, beta: float) -> np.ndarray:
        """Local matrices (nf, 12, 12) of the wall-viscosity part of the Jacobian."""
        coef = u[self.fu.element_dofs]  # (nb, nf)
        uu = np.einsum("if,idfq->dfq", coef, np.array([np.asarray(p) for (p,) in self.fu.basis]))
        strain = np.einsum("if,iabfq->abfq", coef, self.sym)
        gd = shear_rate_from_strain((strain[0, 0], strain[1, 1], strain[0, 1]))
        safe = np.maximum(gd, 1e-300)
        unit = strain / safe[None, None]
        cprime = 2.0 * tangent / safe
        # d mu_f for each trial function j: cprime * (N : D(phi_j)).
        dmu = cprime[None] * np.einsum("abfq,jabfq->jfq", unit, self.sym)
        dn = np.einsum("abfq,bfq->afq", strain, self.n)
        snn_u = np.sum(dn * self.n, axis=0)
        snt_u = np.sum(dn * self.t, axis=0)
        un = np.sum(uu * self.n, axis=0)
        ut = np.sum(uu * self.t, axis=0)
        # Wall form with unit viscosity, as a function of the test function i.
        form = -2.0 * (snn_u[None] * self.vn + self.snn * un[None])
        if beta == 0.0:
            form += -2.0 * (snt_u[None] * self.vt + self.snt * ut[None])
        elif not np.isinf(beta):
            form += ut[None] * self.vt / beta
        return np.einsum("fq,ifq,jfq->fij", self.dx, form, dmu)


def _facet_h(fu: FacetBasis) -> np.ndarray:
    """Facet length h at the facet quadrature points (m), as scikit-fem's ``w.h``."""
    return np.asarray(fu.default_parameters()["h"])


def _mul(a, n):
    """Matrix-vector product over the leading axes: ``(a n)_i = a_ij n_j``."""
    return np.einsum("ij...,j...->i...", a, n)

"""Ridge regression of POD coefficients, the penalty and feature degree chosen by GCV.

Targets are reduced to their mean plus POD modes; each mode's coefficient is a ridge regression
on standardised linear or quadratic features, with the penalty chosen by generalised
cross-validation (Golub, Heath & Wahba, Technometrics 21 (1979) 215,
doi:10.1080/00401706.1979.10489751).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Ridge penalties tried, relative to the largest squared singular value of the features.
RIDGE_PENALTIES = np.logspace(-10.0, 2.0, 49)


def poly_features(x: np.ndarray) -> np.ndarray:
    """Linear then quadratic features (all products x_i x_j, i <= j) of (n, f) features."""
    f = x.shape[1]
    quad = [x[:, i] * x[:, j] for i in range(f) for j in range(i, f)]
    return np.column_stack([x, *quad]) if quad else x


@dataclass
class RidgePOD:
    """Targets (n, m) as mean + POD modes whose coefficients are ridge regressions.

    ``coef`` (p, r) acts on the standardised quadratic features; a mode of degree 1 has zero
    quadratic coefficients.
    """

    mean: np.ndarray
    basis: np.ndarray
    feat_mean: np.ndarray
    feat_scale: np.ndarray
    coef: np.ndarray
    degree: list[int]
    lam: list[float]

    @classmethod
    def fit(cls, x: np.ndarray, y: np.ndarray, *, max_modes: int, energy: float) -> RidgePOD:
        n = len(y)
        mean = y.mean(axis=0)
        yc = y - mean
        _, s, vt = np.linalg.svd(yc, full_matrices=False)
        total = float(np.sum(s**2))
        if total <= 1e-30 * max(float(np.sum(mean**2)), 1e-300):
            r = 0
        else:
            share = np.cumsum(s**2) / total
            r = int(min(max_modes, np.searchsorted(share, energy) + 1, n - 1, len(s)))
        basis = vt[:r]
        c = yc @ basis.T  # (n, r)
        feats = poly_features(x)
        fm = feats.mean(axis=0)
        fs = feats.std(axis=0)
        fs = np.where(fs > 1e-12, fs, 1.0)
        z = (feats - fm) / fs
        n_lin = x.shape[1]
        coef = np.zeros((z.shape[1], r))
        degree, lam = [], []
        best_g = np.full(r, np.inf)
        for deg, zd in ((1, z[:, :n_lin]), (2, z)):
            if zd.shape[1] == 0 or r == 0:
                continue
            g, w, lam_d = ridge_gcv(zd, c)
            for k in range(r):
                # quadratic features only where they improve GCV clearly (a simpler model wins ties)
                if g[k] < (best_g[k] if deg == 1 else 0.9 * best_g[k]):
                    best_g[k] = g[k]
                    coef[:, k] = 0.0
                    coef[: zd.shape[1], k] = w[:, k]
                    if len(degree) <= k:
                        degree.append(deg)
                        lam.append(lam_d[k])
                    else:
                        degree[k], lam[k] = deg, lam_d[k]
        return cls(mean, basis, fm, fs, coef, degree, lam)

    def predict(self, x: np.ndarray) -> np.ndarray:
        z = (poly_features(x) - self.feat_mean) / self.feat_scale
        return self.mean + (z @ self.coef) @ self.basis

    def to_json(self) -> dict[str, object]:
        return {
            "mean": self.mean.tolist(),
            "basis": self.basis.tolist(),
            "feat_mean": self.feat_mean.tolist(),
            "feat_scale": self.feat_scale.tolist(),
            "coef": self.coef.tolist(),
            "degree": self.degree,
            "lam": self.lam,
        }

    @classmethod
    def from_json(cls, d: dict[str, Any], m: int) -> RidgePOD:
        basis = np.asarray(d["basis"], dtype=float).reshape(-1, m)
        p = len(d["feat_mean"])
        return cls(
            np.asarray(d["mean"], dtype=float),
            basis,
            np.asarray(d["feat_mean"], dtype=float),
            np.asarray(d["feat_scale"], dtype=float),
            np.asarray(d["coef"], dtype=float).reshape(p, len(basis)),
            list(d["degree"]),
            list(d["lam"]),
        )


def ridge_gcv(z: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """Ridge of every column of ``c`` (n, r) on centred ``z`` (n, p), penalty by GCV.

    Returns the GCV score (r,), the coefficients (p, r) and the penalties chosen. With the SVD
    ``z = U S V^T`` the fit for penalty ``l`` shrinks ``U^T c`` by ``f = s^2 / (s^2 + l)``;
    GCV = n |c - fit|^2 / (n - sum f)^2.
    """
    n = len(z)
    u, s, vt = np.linalg.svd(z, full_matrices=False)
    keep = s > 1e-12 * max(float(s[0]) if len(s) else 0.0, 1e-300)
    u, s, vt = u[:, keep], s[keep], vt[keep]
    if len(s) == 0:
        g = n * np.sum(c**2, axis=0) / n**2
        return g, np.zeros((z.shape[1], c.shape[1])), [math.inf] * c.shape[1]
    lams = RIDGE_PENALTIES * s[0] ** 2
    utc = u.T @ c  # (q, r)
    f = s[None, :] ** 2 / (s[None, :] ** 2 + lams[:, None])  # (L, q)
    fit = np.einsum("iq,lq,qr->lir", u, f, utc)  # (L, n, r)
    res2 = np.sum((c[None] - fit) ** 2, axis=1)  # (L, r)
    # fits closer than 1e-10 of the signal are equally good (round-off): ties go to more
    # shrinkage and, in the caller, to the linear features
    res2 = np.maximum(res2, 1e-20 * np.sum(c**2, axis=0)[None, :])
    dof = f.sum(axis=1)  # (L,)
    gcv = n * res2 / np.maximum(n - dof, 1e-12)[:, None] ** 2
    # an interpolating fit (no residual degree of freedom left) is not a model
    gcv[dof > n - 1.0] = np.inf
    best = len(lams) - 1 - np.argmin(gcv[::-1], axis=0)  # (r,): the largest of tied penalties
    shrink = s[None, :] / (s[None, :] ** 2 + lams[best][:, None])  # (r, q)
    coef = vt.T @ (shrink.T * utc)  # (p, r)
    return gcv[best, np.arange(c.shape[1])], coef, [float(lams[b]) for b in best]

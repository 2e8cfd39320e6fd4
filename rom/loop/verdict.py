"""The loop's verdict on what its final model leaves: ``unexplained`` structure or noise.

Two checks on the outer held-out residual of the final model (:mod:`rom.loop.select`):

- :func:`discrepancy_check`, generic: a sparse regression of the residual on the standardised
  descriptors and their squares (forward selection by the leave-one-out error), whose
  leave-one-out R^2 is compared with that of the same procedure on permuted residuals. A
  permutation p-value below ``unexplained_alpha`` says a missing term; otherwise the residual
  is exchangeable noise as far as the descriptors can tell.
- :func:`unexplained`: where the held-out misfit exceeds the stated noise (chi-square,
  ``noise_p``; where no noise is stated, always, since the misfit cannot then be called
  noise), the descriptors that still carry the residual, each with its partial correlation
  (the other descriptors regressed out) and p-value, and a suggestion of the kind of effect
  that could carry it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from rom.loop.base import Observations
from rom.loop.engine import LoopSettings, noise_p

#: Kind of effect that a descriptor's residual structure suggests.
SUGGESTIONS = {
    "d_over_D": "a wall effect of another form (near-wall porosity, wall friction)",
    "d_over_D0": "the orifice law's size dependence (the empty annulus k d, or arching)",
    "sphericity": "a particle-shape effect",
    "size_spread": "the size distribution",
    "reynolds": "the flow regime (Ergun's constants, a non-bed loss)",
    "superficial_velocity_m_s": "the flow regime or a loss outside the bed",
    "trial_index": "wear or an instrument drift",
    "gas_load": "gas counterflow",
    "gas_flow_m3_s": "gas counterflow",
    "level_height_m": "depth-dependent friction (front/back plates, Janssen stresses)",
    "wall_distance_over_d": "wall friction",
}


@dataclass(frozen=True)
class Unexplained:
    """A descriptor that carries the residual the final model leaves.

    Attributes
    ----------
    descriptor : str
        Descriptor name.
    partial_r : float
        Correlation of the held-out residual with the descriptor after both were regressed on
        ``controls``.
    p_value : float
        Two-sided p-value of ``partial_r`` (t-test with ``n - 2 - len(controls)`` degrees of
        freedom), not adjusted.
    significant : bool
        Whether ``p_value`` times the number of descriptors tested is below
        ``unexplained_alpha`` (Bonferroni).
    controls : tuple of str
        The descriptors regressed out.
    suggestion : str
        The kind of effect that could carry it.
    """

    descriptor: str
    partial_r: float
    p_value: float
    significant: bool
    controls: tuple[str, ...]
    suggestion: str


@dataclass(frozen=True)
class Discrepancy:
    """Outcome of the generic discrepancy check.

    Attributes
    ----------
    method : str
        What was done.
    terms : tuple of str
        Terms the sparse regression selected (``x`` or ``x^2`` of a descriptor).
    loo_r2 : float
        Leave-one-out R^2 of the residual explained by those terms (<= 0: nothing).
    p_value : float
        Share of permuted residuals for which the same procedure did at least as well.
    verdict : str
        ``missing term`` or ``noise``.
    """

    method: str
    terms: tuple[str, ...]
    loo_r2: float
    p_value: float
    verdict: str


def held_out_residual(obs: Observations, pred: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points with a prediction and their residual ``ln(meas / pred)`` (or relative, linear)."""
    ok = np.isfinite(pred)
    if obs.residual == "log":
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.log(obs.measured[ok] / pred[ok])
    else:
        r = (obs.measured[ok] - pred[ok]) / float(np.mean(np.abs(obs.measured)))
    good = np.isfinite(r)
    idx = np.flatnonzero(ok)[good]
    return idx, r[good]


def _descriptors(obs: Observations, idx: np.ndarray) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    if idx.size == 0:
        return out
    for k, v in obs.descriptors.items():
        x = v[idx]
        if np.all(np.isfinite(x)) and np.ptp(x) > 1e-12 * max(float(np.max(np.abs(x))), 1e-300):
            out[k] = x
    return out


def _press(a: np.ndarray, y: np.ndarray) -> float:
    """Leave-one-out sum of squares of the least-squares fit ``a c = y`` (hat matrix)."""
    q, _ = np.linalg.qr(a)
    h = np.sum(q * q, axis=1)
    e = y - q @ (q.T @ y)
    if np.any(h >= 1.0 - 1e-10):
        return math.inf
    return float(np.sum((e / (1.0 - h)) ** 2))


def _sparse_loo_r2(x: np.ndarray, y: np.ndarray, max_terms: int) -> tuple[float, list[int]]:
    n = y.size
    one = np.ones((n, 1))
    base = _press(one, y)
    if not base > 0.0:
        return 0.0, []
    chosen: list[int] = []
    best = base
    while len(chosen) < max_terms:
        trial = []
        for j in range(x.shape[1]):
            if j in chosen:
                continue
            trial.append((_press(np.column_stack([one, x[:, chosen + [j]]]), y), j))
        if not trial:
            break
        value, j = min(trial)
        if not value < best:
            break
        best = value
        chosen.append(j)
    return 1.0 - best / base, chosen


def discrepancy_check(
    obs: Observations, pred: np.ndarray, settings: LoopSettings
) -> Discrepancy | None:
    """Generic check of the held-out residual for a missing term; None if too few points."""
    idx, r = held_out_residual(obs, pred)
    desc = _descriptors(obs, idx)
    if r.size < 6 or not desc:
        return None
    names, cols = [], []
    for k, v in desc.items():
        z = (v - v.mean()) / v.std()
        names += [k, f"{k}^2"]
        cols += [z, z * z - 1.0]
    x = np.column_stack(cols)
    max_terms = max(1, min(4, r.size // 6))
    r2, chosen = _sparse_loo_r2(x, r, max_terms)
    rng = np.random.default_rng(settings.seed + 7)
    at_least = sum(
        _sparse_loo_r2(x, rng.permutation(r), max_terms)[0] >= r2
        for _ in range(settings.n_permutations)
    )
    p = (1 + at_least) / (1 + settings.n_permutations)
    return Discrepancy(
        method=(
            "forward-selected linear regression of the outer held-out residual on the "
            "standardised descriptors and their squares (leave-one-out error), against "
            f"{settings.n_permutations} permutations of the residual"
        ),
        terms=tuple(names[j] for j in chosen),
        loo_r2=float(r2),
        p_value=float(p),
        verdict="missing term" if p < settings.unexplained_alpha and r2 > 0.0 else "noise",
    )


def _partial(
    x: np.ndarray, r: np.ndarray, others: dict[str, np.ndarray]
) -> tuple[float, float, tuple[str, ...]]:
    """Partial correlation of ``r`` with ``x`` given ``others`` (fewer where too few points)."""
    n = r.size
    names = list(others)
    # keep at most n - 4 controls, the least collinear with x first
    names.sort(key=lambda k: abs(float(np.corrcoef(others[k], x)[0, 1])))
    names = names[: max(0, n - 4)]
    while True:
        a = np.column_stack([np.ones(n), *[others[k] for k in names]])
        rank = int(np.linalg.matrix_rank(a)) - 1
        rx = x - a @ np.linalg.lstsq(a, x, rcond=None)[0]
        rr = r - a @ np.linalg.lstsq(a, r, rcond=None)[0]
        if np.std(rx) > 1e-9 * np.std(x) or not names:
            break
        names.pop()  # x is explained by the controls: drop the most collinear one
    dof = n - 2 - rank
    if np.std(rx) == 0.0 or np.std(rr) == 0.0 or dof < 1:
        return math.nan, math.nan, tuple(names)
    pr = float(np.corrcoef(rx, rr)[0, 1])
    t = pr * math.sqrt(dof / max(1.0 - pr * pr, 1e-300))
    return pr, float(2.0 * stats.t.sf(abs(t), dof)), tuple(names)


def unexplained(
    obs: Observations,
    pred: np.ndarray,
    settings: LoopSettings,
    discrepancy: Discrepancy | None,
) -> tuple[tuple[Unexplained, ...], str]:
    """Descriptors that carry a held-out misfit beyond the noise, and the verdict in words.

    Returns
    -------
    tuple
        The descriptors (significant ones first, at most three; empty where the misfit is
        within the noise) and a sentence saying why.
    """
    idx, r = held_out_residual(obs, pred)
    if r.size < 4:
        return (), "too few held-out predictions to judge"
    p_chi = noise_p(obs, pred)
    generic = (
        f"the generic discrepancy check says {discrepancy.verdict} (permutation p = "
        f"{discrepancy.p_value:.3g})"
        if discrepancy is not None
        else "too few points for the generic discrepancy check"
    )
    if math.isfinite(p_chi):
        basis = f"chi-square of the held-out misfit against the stated noise: p = {p_chi:.3g}"
        if not p_chi < settings.noise_p:
            return (), f"held-out misfit within the noise ({basis}; {generic})"
        basis = f"{basis}; {generic}"
    else:
        # without a stated noise the misfit cannot be called noise: the strongest
        # descriptors are listed, with their significance
        basis = f"no noise stated, so the misfit cannot be tested against it; {generic}"
    desc = _descriptors(obs, idx)
    rows = []
    for k, x in desc.items():
        pr, p, controls = _partial(x, r, {o: v for o, v in desc.items() if o != k})
        if math.isfinite(p):
            rows.append((p, k, pr, controls))
    if not rows:
        return (), f"misfit beyond the noise ({basis}) but no descriptor can be tested"
    rows.sort()
    m = len(rows)
    out = tuple(
        Unexplained(k, pr, p, p * m < settings.unexplained_alpha, c, SUGGESTIONS.get(k, "?"))
        for p, k, pr, c in rows[:3]
    )
    sig = [u for u in out if u.significant]
    named = sig or out[:1]
    what = "; ".join(
        f"{u.descriptor} (partial r = {u.partial_r:+.2f}, p = {u.p_value:.2g}): {u.suggestion}"
        for u in named
    )
    if sig:
        lead = "structure remains that no library effect explains"
    elif math.isfinite(p_chi):
        lead = "misfit beyond the noise, no descriptor significant after Bonferroni; the strongest"
    else:
        lead = "no descriptor significant after Bonferroni; the strongest"

    return out, f"{lead} ({basis}): {what}"


__all__ = ["SUGGESTIONS", "Discrepancy", "Unexplained", "discrepancy_check", "unexplained"]

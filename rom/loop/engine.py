"""Fits, held-out checks, residual structure, trace scores and acceptance of the loop.

For one quantity (:mod:`rom.loop.models`) and its candidate effects (:mod:`rom.loop.effects`):

1. **calibrate** the baseline: least squares on the log residual ``ln(pred / meas)`` (or on
   ``pred - meas`` for velocity profiles), weighted by the measurement noise where the file
   gives it (:func:`fit`);
2. **residual structure**: per-point misfit, its correlation and partial correlation with the
   quantity's descriptors and binned partial dependence (:func:`residual_structure`);
3. **trace**: each applicable effect is ranked by the share of the current residual that its
   linearised signature explains once the directions of the parameters already free are
   projected out (a score test; :func:`trace_scores`);
4. **acceptance** (:func:`accept`): an effect refitted with everything already free pays if
   the held-out error (leave-one-out, or condition-grouped k-fold stratified by material or
   case for larger sets; never the fitted points) falls by at least ``min_cv_gain``; the
   per-point fall of the held-out squared error is significant (paired z >=
   ``min_paired_z``); where the noise is known, the held-out misfit of the current model is
   beyond what the noise explains (chi-square, ``noise_p``); and AICc falls by at least
   ``min_delta_ic``.

The search over effects and its outer cross-validation are in :mod:`rom.loop.select`, the
verdict on what remains in :mod:`rom.loop.verdict`.

All fits are seeded and deterministic.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import optimize, stats

from rom.loop.base import Observations, Parameter, QuantityModel
from rom.loop.effects import Effect

#: Error metrics by residual kind: name and definition.
ERROR_METRICS = {
    "log": ("rms_rel_error", "sqrt(mean((predicted / measured - 1)^2)), dimensionless"),
    "linear": (
        "nrmse",
        "sqrt(mean((predicted - measured)^2)) / mean(|measured|), dimensionless",
    ),
}


def error_metric(obs: Observations) -> tuple[str, str]:
    """Name and definition of the error metric of ``obs``."""
    return ERROR_METRICS[obs.residual]


@dataclass(frozen=True)
class LoopSettings:
    """Thresholds and sizes of the loop.

    Attributes
    ----------
    max_loo : int
        Up to this many points the (inner) held-out check is leave-one-out, beyond it grouped
        k-fold.
    n_folds : int
        Folds of the inner grouped k-fold.
    outer_folds : int
        Folds of the outer cross-validation that judges the whole selection (grouped by
        material where there are at least ``min_outer_materials`` materials; else as the inner
        scheme).
    min_outer_materials : int
        Fewest materials for the outer folds to hold out whole materials.
    seed : int
        Seed of the fold assignment.
    min_cv_gain : float
        Smallest relative fall of the held-out error for an effect to count [-].
    min_paired_z : float
        Smallest z of the paired per-point fall of the held-out squared error [-].
    noise_p : float
        Largest chi-square p-value of the current held-out misfit given the noise for there to
        be anything left to explain (used only where the noise is known) [-].
    min_delta_ic : float
        Smallest fall of AICc [-].
    max_effects : int
        At most this many effects are added.
    min_trace_score : float
        Candidates whose trace score is below this share of the residual are not refitted [-].
    max_refits : int
        At most this many candidates, by trace score, are refitted in each round.
    physical_margin : float
        A physical effect is preferred to a passing non-physical one (calibration, non-bed loss)
        only if its held-out error is lower by this fraction [-].
    min_calibration_gain : float
        Smallest relative fall of the held-out error for a richer calibration level [-].
    form_p : float
        p-value below which the residual's correlation with an added effect's own descriptor
        says that the effect's form does not fit [-].
    unexplained_alpha : float
        Family-wise level of the descriptor tests of the ``unexplained`` verdict [-].
    n_permutations : int
        Permutations of the generic discrepancy check.
    nested : bool
        Whether the selection is repeated inside an outer cross-validation (False: the outer
        errors are those of the baseline and the selected model refitted per outer fold,
        without repeating the selection; quicker, not an honest held-out figure).
    """

    max_loo: int = 30
    n_folds: int = 5
    outer_folds: int = 5
    min_outer_materials: int = 4
    seed: int = 0
    min_cv_gain: float = 0.10
    min_paired_z: float = 2.0
    noise_p: float = 0.01
    min_delta_ic: float = 2.0
    max_effects: int = 3
    min_trace_score: float = 0.02
    max_refits: int = 4
    physical_margin: float = 0.10
    min_calibration_gain: float = 0.05
    form_p: float = 0.01
    unexplained_alpha: float = 0.05
    n_permutations: int = 200
    nested: bool = True


# --------------------------------------------------------------------------------------------
# Fitting
# --------------------------------------------------------------------------------------------


def all_parameters(
    model: QuantityModel, effects: Sequence[Effect], obs: Observations
) -> tuple[Parameter, ...]:
    """Calibration parameters of the model followed by those of each effect."""
    out = list(model.parameters(obs))
    for e in effects:
        out.extend(e.parameters)
    return tuple(out)


def predict(
    model: QuantityModel, effects: Sequence[Effect], obs: Observations, theta: np.ndarray
) -> np.ndarray:
    """Prediction of ``model`` extended by ``effects`` at parameters ``theta`` (obs.unit)."""
    n_cal = len(theta) - sum(len(e.parameters) for e in effects)
    terms = model.terms(obs, theta[:n_cal])
    pos = n_cal
    for e in effects:
        q = len(e.parameters)
        terms = e.apply(terms, obs, theta[pos : pos + q])
        pos += q
    return model.evaluate(obs, terms)


def _scale(obs: Observations) -> np.ndarray:
    return np.ones(obs.n) if obs.noise is None else obs.noise


def weighted_residual(pred: np.ndarray, obs: Observations) -> np.ndarray:
    """The fitted residual over the noise (noise 1 where unknown).

    ``ln(pred / meas)`` for ``obs.residual == "log"`` (10 where pred <= 0), ``pred - meas``
    for ``"linear"``.
    """
    if obs.residual == "linear":
        return (pred - obs.measured) / _scale(obs)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.log(pred / obs.measured)
    r = np.where(np.isfinite(r), r, 10.0)
    return r / _scale(obs)


def relative_residual(obs: Observations, pred: np.ndarray) -> np.ndarray:
    """Misfit per point for reports: ``meas / pred - 1`` (log) or ``(meas - pred) / mean|meas|``."""
    if obs.residual == "linear":
        return (obs.measured - pred) / float(np.mean(np.abs(obs.measured)))
    return obs.measured / pred - 1.0


@dataclass(frozen=True)
class Fit:
    """A fitted model.

    Attributes
    ----------
    names : tuple of str
        Parameter names.
    theta, std : numpy.ndarray, shape (p,)
        Fitted values and standard uncertainties (linearised, scaled by the residual variance;
        NaN where not identifiable).
    predicted : numpy.ndarray, shape (n,)
        Fitted prediction.
    z : numpy.ndarray, shape (n,)
        Weighted log residual at the fit.
    aicc : float
        Corrected Akaike information criterion with a free residual scale (inf when there are
        too few points for the number of parameters).
    success : bool
        Whether the optimiser reported convergence.
    """

    names: tuple[str, ...]
    theta: np.ndarray
    std: np.ndarray
    predicted: np.ndarray
    z: np.ndarray
    aicc: float
    success: bool


def aicc(rss: float, n: int, k: int) -> float:
    """AICc of a Gaussian least-squares fit with ``k`` parameters and a free scale.

    ``n ln(rss / n) + 2 K + 2 K (K + 1) / (n - K - 1)``, ``K = k + 1`` (Hurvich & Tsai,
    Biometrika 76 (1989) 297, doi:10.1093/biomet/76.2.297); inf when ``n - K - 1 <= 0``.
    """
    kk = k + 1
    if n - kk - 1 <= 0:
        return math.inf
    return n * math.log(max(rss, 1e-300) / n) + 2 * kk + 2 * kk * (kk + 1) / (n - kk - 1)


def _jacobian(
    fun: Callable[[np.ndarray], np.ndarray], x: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> np.ndarray:
    """Central differences inside the bounds (one-sided at a bound)."""
    f0 = fun(x)
    jac = np.empty((f0.size, x.size))
    for j in range(x.size):
        h = 1e-6 * max(upper[j] - lower[j], 1e-12)
        xp, xm = x.copy(), x.copy()
        xp[j] = min(x[j] + h, upper[j])
        xm[j] = max(x[j] - h, lower[j])
        jac[:, j] = (fun(xp) - fun(xm)) / (xp[j] - xm[j])
    return jac


def fit(
    model: QuantityModel,
    effects: Sequence[Effect],
    obs: Observations,
    start: dict[str, float] | None = None,
) -> Fit:
    """Least squares of the weighted log residual over all free parameters.

    Parameters
    ----------
    model, effects, obs
        The model, its effects and the data.
    start : dict, optional
        Start values by parameter name (default: each parameter's ``initial``).
    """
    params = all_parameters(model, effects, obs)
    names = tuple(p.name for p in params)
    lower = np.array([p.lower for p in params])
    upper = np.array([p.upper for p in params])
    x0 = np.array([(start or {}).get(p.name, p.initial) for p in params])
    x0 = np.clip(x0, lower, upper)

    def fun(x: np.ndarray) -> np.ndarray:
        return weighted_residual(predict(model, effects, obs, x), obs)

    if params:
        res = optimize.least_squares(
            fun,
            x0,
            bounds=(lower, upper),
            method="trf",
            x_scale="jac",
            xtol=1e-10,
            ftol=1e-10,
            gtol=1e-10,
            max_nfev=400,
        )
        # the optimiser keeps iterates strictly inside the bounds: snap those at a bound onto it
        span = upper - lower
        theta = np.where(np.abs(res.x - lower) <= 1e-9 * span, lower, res.x)
        theta = np.where(np.abs(upper - theta) <= 1e-9 * span, upper, theta)
        success = bool(res.success)
    else:
        theta, success = x0, True
    z = fun(theta)
    rss = float(z @ z)
    n, k = obs.n, len(params)
    std = np.full(k, math.nan)
    if k and n > k:
        jac = _jacobian(fun, theta, lower, upper)
        s2 = rss / (n - k)
        if obs.noise is not None:
            s2 = max(s2, 1.0)  # the stated noise is a floor of the residual scale
        cov = np.linalg.pinv(jac.T @ jac) * s2
        std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    return Fit(
        names=names,
        theta=theta,
        std=std,
        predicted=predict(model, effects, obs, theta),
        z=z,
        aicc=aicc(rss, n, k),
        success=success,
    )


# --------------------------------------------------------------------------------------------
# Held-out check
# --------------------------------------------------------------------------------------------


def make_folds(obs: Observations, settings: LoopSettings) -> list[np.ndarray]:
    """Test index sets of the held-out check.

    Leave-one-out up to ``settings.max_loo`` points; beyond, the condition groups are dealt
    to ``n_folds`` folds, shuffled (seeded) within each owner of calibration parameters (the
    material, or the case of a profile) and dealt round robin so that every owner keeps
    training points in every fold.
    """
    n = obs.n
    if n <= settings.max_loo:
        return [np.array([i]) for i in range(n)]
    rng = np.random.default_rng(settings.seed)
    groups = list(dict.fromkeys(obs.groups))
    owners = obs.owner_of
    material_of = {g: owners[obs.groups.index(g)] for g in groups}
    fold_of: dict[str, int] = {}
    offset = 0
    for mat in dict.fromkeys(owners):
        mine = [g for g in groups if material_of[g] == mat]
        for j, i in enumerate(rng.permutation(len(mine))):
            fold_of[mine[i]] = (offset + j) % settings.n_folds
        offset += len(mine)
    folds = [
        np.array([i for i, g in enumerate(obs.groups) if fold_of[g] == f])
        for f in range(settings.n_folds)
    ]
    return [f for f in folds if f.size]


def cross_validate(
    model: QuantityModel,
    effects: Sequence[Effect],
    obs: Observations,
    folds: Sequence[np.ndarray],
    start: dict[str, float] | None = None,
) -> np.ndarray:
    """Held-out predictions, shape (n,); NaN where a point cannot be predicted.

    A point cannot be predicted when a parameter of its owner (a calibrated porosity) has no
    training point left.
    """
    out = np.full(obs.n, math.nan)
    for test in folds:
        train = np.setdiff1d(np.arange(obs.n), test)
        if train.size == 0:
            continue
        f = fit(model, effects, obs.subset(train), start)
        out[test] = held_out_prediction(model, effects, f, obs.subset(test))
    return out


def held_out_prediction(
    model: QuantityModel, effects: Sequence[Effect], f: Fit, te: Observations
) -> np.ndarray:
    """Prediction of the fit ``f`` (made on other points) at the points ``te``; NaN where not.

    The parameters are named, so the training fit transfers to the test points by name; a
    parameter of the test points that the fit lacks (the porosity of a material without
    training points) leaves its owner's points unpredicted, and a calibration term without an
    owner (the scale of a file without training points) all of them.
    """
    by_name = dict(zip(f.names, f.theta, strict=True))
    ok = np.ones(te.n, dtype=bool)
    theta_te = []
    for p in all_parameters(model, effects, te):
        if p.name in by_name:
            theta_te.append(by_name[p.name])
        else:
            theta_te.append(p.initial)
            if p.owner is None:
                ok[:] = False
            else:
                ok &= np.array([m != p.owner for m in te.owner_of])
    pred = predict(model, effects, te, np.array(theta_te))
    return np.where(ok, pred, math.nan)


def error(pred: np.ndarray, obs: Observations) -> float:
    """The error metric of ``obs`` (:func:`error_metric`) over the points with a prediction."""
    ok = np.isfinite(pred)
    if not np.any(ok):
        return math.nan
    m = obs.measured[ok]
    if obs.residual == "linear":
        return float(np.sqrt(np.mean((pred[ok] - m) ** 2)) / np.mean(np.abs(m)))
    return float(np.sqrt(np.mean((pred[ok] / m - 1.0) ** 2)))


# --------------------------------------------------------------------------------------------
# Residual structure and trace
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Dependence:
    """How the residual depends on one descriptor.

    Attributes
    ----------
    descriptor : str
        Descriptor name.
    pearson, spearman : float
        Correlation of the log residual ``ln(meas / pred)`` with the descriptor.
    partial : float
        Correlation after both were regressed on the other varying descriptors (NaN when there
        are too few points).
    bins : tuple of (x, mean relative residual, count)
        Binned partial dependence (quantile bins).
    """

    descriptor: str
    pearson: float
    spearman: float
    partial: float
    bins: tuple[tuple[float, float, int], ...]


def _varying(x: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(x)) and np.ptp(x) > 1e-12 * max(np.max(np.abs(x)), 1e-300))


def residual_structure(obs: Observations, pred: np.ndarray, n_bins: int = 4) -> list[Dependence]:
    """Correlation and partial dependence of the residual on each varying descriptor."""
    ok = np.isfinite(pred)
    rel = relative_residual(obs, pred)[ok]
    r = np.log(obs.measured[ok] / pred[ok]) if obs.residual == "log" else rel
    desc = {k: v[ok] for k, v in obs.descriptors.items() if _varying(v[ok])}
    out = []
    names = list(desc)
    for name in names:
        x = desc[name]
        pear = float(np.corrcoef(x, r)[0, 1]) if np.std(r) > 0 else math.nan
        spear = float(stats.spearmanr(x, r).statistic) if np.std(r) > 0 else math.nan
        others = [desc[o] for o in names if o != name]
        partial = math.nan
        if r.size > len(others) + 3 and np.std(r) > 0:
            a = np.column_stack([np.ones(r.size), *others]) if others else np.ones((r.size, 1))
            rx = x - a @ np.linalg.lstsq(a, x, rcond=None)[0]
            rr = r - a @ np.linalg.lstsq(a, r, rcond=None)[0]
            if np.std(rx) > 1e-12 * max(np.std(x), 1e-300) and np.std(rr) > 0:
                partial = float(np.corrcoef(rx, rr)[0, 1])
        edges = np.unique(np.quantile(x, np.linspace(0.0, 1.0, n_bins + 1)))
        bins = []
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            sel = (x >= lo) & ((x < hi) | (hi == edges[-1]))
            if np.any(sel):
                bins.append((float(np.mean(x[sel])), float(np.mean(rel[sel])), int(sel.sum())))
        out.append(Dependence(name, pear, spear, partial, tuple(bins)))
    return out


def trace_scores(
    model: QuantityModel,
    current: Sequence[Effect],
    current_fit: Fit,
    candidates: Sequence[Effect],
    obs: Observations,
) -> dict[str, tuple[float, str]]:
    """Share of the current residual explained by each candidate's signature.

    The signature of an effect is the derivative of the weighted log residual with respect to
    its parameters at their off values; the derivatives of the parameters already free are
    projected out, so an effect that a calibration parameter can mimic scores nothing. The
    score is ``|P r|^2 / |r|^2`` with ``P`` the projector on the remaining signature (the
    score-test statistic of the added parameters, normalised).

    Returns
    -------
    dict
        Effect name -> (score in [0, 1], note).
    """
    params = all_parameters(model, current, obs)
    lower = np.array([p.lower for p in params])
    upper = np.array([p.upper for p in params])
    theta = current_fit.theta
    r = current_fit.z

    def base_fun(x: np.ndarray) -> np.ndarray:
        return weighted_residual(predict(model, current, obs, x), obs)

    j_cur = _jacobian(base_fun, theta, lower, upper) if params else np.zeros((obs.n, 0))
    q_cur = np.linalg.qr(j_cur)[0] if j_cur.shape[1] else np.zeros((obs.n, 0))
    out: dict[str, tuple[float, str]] = {}
    for e in candidates:
        ext = [*current, e]
        null = np.array([p.initial for p in e.parameters])
        lo = np.array([p.lower for p in e.parameters])
        hi = np.array([p.upper for p in e.parameters])

        def fun(phi: np.ndarray, ext: list[Effect] = ext) -> np.ndarray:
            return weighted_residual(predict(model, ext, obs, np.concatenate([theta, phi])), obs)

        s = _jacobian(fun, null, lo, hi)
        s_perp = s - q_cur @ (q_cur.T @ s)
        if np.linalg.norm(s_perp) <= 1e-6 * max(np.linalg.norm(s), 1e-300):
            out[e.name] = (0.0, "signature confounded with the free parameters")
            continue
        # parameters at a bound when off may only move one way (an effect acts in the direction
        # of its mechanism): drop the directions that the residual asks to go the wrong way
        cols = list(range(s_perp.shape[1]))
        while cols:
            coef = np.linalg.lstsq(s_perp[:, cols], r, rcond=None)[0]
            step = -coef  # the parameter change that reduces |r + S dphi|
            wrong = [
                c
                for c, st in zip(cols, step, strict=True)
                if (null[c] <= lo[c] and st < 0.0) or (null[c] >= hi[c] and st > 0.0)
            ]
            if not wrong:
                break
            cols = [c for c in cols if c not in wrong]
        if not cols:
            out[e.name] = (0.0, "the residual asks for the unphysical sign of the effect")
            continue
        explained = s_perp[:, cols] @ coef
        rr = float(r @ r)
        out[e.name] = (float(explained @ explained / rr) if rr > 0 else 0.0, "")
    return out


# --------------------------------------------------------------------------------------------
# Acceptance
# --------------------------------------------------------------------------------------------


def noise_p(obs: Observations, cv_pred: np.ndarray) -> float:
    """Chi-square p-value of the held-out misfit given the stated noise (NaN if unknown)."""
    if obs.noise is None:
        return math.nan
    ok = np.isfinite(cv_pred)
    z = weighted_residual(cv_pred[ok], obs.subset(np.flatnonzero(ok)))
    return float(stats.chi2.sf(float(z @ z), int(ok.sum())))


def paired_z(obs: Observations, cv_cur: np.ndarray, cv_new: np.ndarray) -> float:
    ok = np.isfinite(cv_cur) & np.isfinite(cv_new)
    if ok.sum() < 3:
        return math.nan
    sub = obs.subset(np.flatnonzero(ok))
    d = weighted_residual(cv_cur[ok], sub) ** 2 - weighted_residual(cv_new[ok], sub) ** 2
    sd = float(np.std(d, ddof=1))
    if sd == 0.0:
        return math.inf if np.mean(d) > 0 else -math.inf
    return float(np.mean(d) / (sd / math.sqrt(d.size)))


def accept(
    settings: LoopSettings,
    cv_cur: float,
    cv_new: float,
    paired_z: float,
    delta_aicc: float,
    noise_p: float,
) -> tuple[bool, str]:
    """Whether an effect pays, and why (or why not)."""
    if not math.isfinite(cv_new):
        return False, "held-out error not available"
    if cv_new > (1.0 - settings.min_cv_gain) * cv_cur:
        return False, (
            f"held-out error {cv_new:.4g} not below {1.0 - settings.min_cv_gain:g} x {cv_cur:.4g}"
        )
    if not paired_z >= settings.min_paired_z:
        return False, (
            f"per-point fall of the held-out error not significant (z = {paired_z:.3g} < "
            f"{settings.min_paired_z:g})"
        )
    if math.isfinite(noise_p) and noise_p > settings.noise_p:
        return False, f"current held-out misfit within the noise (chi-square p = {noise_p:.3g})"
    if not delta_aicc <= -settings.min_delta_ic:
        return False, f"AICc falls by {-delta_aicc:.3g} < {settings.min_delta_ic:g}"
    return True, (
        f"held-out error {cv_cur:.4g} -> {cv_new:.4g} (paired z = {paired_z:.3g}), "
        f"AICc {delta_aicc:+.3g}"
    )


__all__ = [
    "ERROR_METRICS",
    "Dependence",
    "Fit",
    "LoopSettings",
    "accept",
    "all_parameters",
    "held_out_prediction",
    "noise_p",
    "paired_z",
    "cross_validate",
    "fit",
    "make_folds",
    "predict",
    "residual_structure",
    "error",
    "error_metric",
    "trace_scores",
    "weighted_residual",
]

"""The loop's search: calibration first, then effects by greedy selection, judged by an outer CV.

For one quantity (:mod:`rom.loop.models`) and its candidate effects (:mod:`rom.loop.effects`),
:func:`select` runs on one data set:

1. **calibration before physics**: the baseline's calibration levels (for the pressure drop:
   none, one overall scale, Ergun's two constants; other quantities have theirs built in, such
   as Beverloo's C and k) are compared by held-out error; a richer level is kept if it lowers
   it by ``min_calibration_gain``. What a scale or offset explains is thus never offered to a
   physical effect;
2. **greedy selection**: in each round the applicable effects are ranked by trace score
   (:func:`rom.loop.engine.trace_scores`, the directions of the free parameters projected
   out), those above ``min_trace_score`` are refitted with everything already free and checked
   by :func:`rom.loop.engine.accept` and for plausibility (:meth:`Effect.implausible`); of
   those that pass, the one with the lowest held-out error is added, except that a physical
   effect must beat every passing non-physical one (calibration drift, non-bed loss) by
   ``physical_margin``. After an effect is added, the residual is checked against the effect's
   own descriptor: a correlation that remains says the effect's form does not fit.

:func:`run_loop` runs :func:`select` on all points (the reported model) and again inside each
fold of an **outer cross-validation** (grouped by material where there are enough materials):
the outer folds never see the selection, so the outer held-out errors before and after are the
headline (``cv_error_before``, ``cv_error_after``) and the inner statistics of the selection on
all points go beside them. What the final model leaves is judged by :mod:`rom.loop.verdict`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import stats

from rom.loop.base import Observations, QuantityModel
from rom.loop.effects import Effect
from rom.loop.engine import (
    Dependence,
    Fit,
    LoopSettings,
    accept,
    cross_validate,
    error,
    fit,
    held_out_prediction,
    make_folds,
    noise_p,
    paired_z,
    residual_structure,
    trace_scores,
)
from rom.loop.verdict import Discrepancy, Unexplained, discrepancy_check, unexplained


@dataclass(frozen=True)
class Trial:
    """One effect tried in one round.

    Attributes
    ----------
    round : int
        Round of the loop (1: on the baseline).
    name, category : str
        The effect.
    score : float
        Trace score on the current residual.
    error, cv_error : float
        In-sample and (inner) held-out error with the effect (NaN when not fitted).
    delta_aicc : float
        AICc with the effect minus without.
    paired_z : float
        z of the per-point fall of the held-out squared error.
    parameters : dict of str to (value, std)
        The effect's fitted parameters.
    accepted : bool
        Whether it was added.
    reason : str
        Why it was or was not added.
    passed : bool
        Whether it passed the acceptance and plausibility checks (added or not).
    """

    round: int
    name: str
    category: str
    score: float
    error: float
    cv_error: float
    delta_aicc: float
    paired_z: float
    parameters: dict[str, tuple[float, float]]
    accepted: bool
    reason: str
    passed: bool = False


@dataclass(frozen=True)
class FormCheck:
    """The residual against an added effect's own descriptor, after the effect was added.

    Attributes
    ----------
    effect, descriptor : str
        The effect and the descriptor that selected it.
    r, p_value : float
        Pearson correlation of the residual with the descriptor and its two-sided p-value.
    fits : bool
        False where the correlation is significant (``p < form_p``): the form does not fit.
    """

    effect: str
    descriptor: str
    r: float
    p_value: float
    fits: bool


@dataclass(frozen=True)
class Selection:
    """Outcome of :func:`select` on one data set."""

    model: QuantityModel
    calibration_level: str
    calibration_trials: tuple[tuple[str, float, bool, str], ...]
    base_fit: Fit
    base_cv: np.ndarray
    added: tuple[Effect, ...]
    fit: Fit
    cv: np.ndarray
    trials: tuple[Trial, ...]
    not_applicable: tuple[tuple[str, str, str], ...]
    form_checks: tuple[FormCheck, ...]
    stop_reason: str
    cv_scheme: str


def calibration_variants(model: QuantityModel, obs: Observations) -> tuple[QuantityModel, ...]:
    """The model at each calibration level to choose from, simplest first (itself if none)."""
    variants = getattr(model, "calibration_variants", None)
    return tuple(variants(obs)) if variants else (model,)


def calibration_level(model: QuantityModel) -> str:
    """Name of the model's calibration level (``built-in`` where it has no levels)."""
    return str(getattr(model, "calibration_level", "built-in"))


def _choose_calibration(
    obs: Observations, model: QuantityModel, folds: list[np.ndarray], settings: LoopSettings
) -> tuple[QuantityModel, Fit, np.ndarray, list[tuple[str, float, bool, str]]]:
    variants = calibration_variants(model, obs)
    chosen = variants[0]
    f, cv = fit(chosen, [], obs), cross_validate(chosen, [], obs, folds)
    cur = error(cv, obs)
    log = [
        (
            calibration_level(chosen),
            cur,
            True,
            "simplest level" if len(variants) > 1 else "the level for data of this size",
        )
    ]
    seen = {tuple(p.name for p in chosen.parameters(obs))}
    for v in variants[1:]:
        names = tuple(p.name for p in v.parameters(obs))
        if names in seen:
            log.append((calibration_level(v), math.nan, False, "same terms as a simpler level"))
            continue
        seen.add(names)
        fv, cvv = fit(v, [], obs), cross_validate(v, [], obs, folds)
        e = error(cvv, obs)
        implausible = [
            p.implausible(float(x)) for p, x in zip(v.parameters(obs), fv.theta, strict=True)
        ]
        why_not = next((w for w in implausible if w), None)
        if why_not:
            log.append((calibration_level(v), e, False, f"implausible: {why_not}"))
        elif math.isfinite(e) and e < (1.0 - settings.min_calibration_gain) * cur:
            log.append((calibration_level(v), e, True, f"held-out error {cur:.4g} -> {e:.4g}"))
            chosen, f, cv, cur = v, fv, cvv, e
        else:
            log.append(
                (
                    calibration_level(v),
                    e,
                    False,
                    f"held-out error {e:.4g} not below {1.0 - settings.min_calibration_gain:g}"
                    f" x {cur:.4g}",
                )
            )
    return chosen, f, cv, log


def _form_check(
    obs: Observations, f: Fit, effect: Effect, settings: LoopSettings
) -> FormCheck | None:
    x = obs.descriptors.get(effect.descriptor)
    if x is None or not np.all(np.isfinite(x)) or np.ptp(x) <= 0.0 or obs.n < 4:
        return None
    z = f.z
    if np.std(z) == 0.0:
        return FormCheck(effect.name, effect.descriptor, 0.0, 1.0, True)
    r, p = stats.pearsonr(x, z)
    return FormCheck(
        effect.name, effect.descriptor, float(r), float(p), bool(not p < settings.form_p)
    )


def select(
    obs: Observations,
    model: QuantityModel,
    candidates: Sequence[Effect],
    settings: LoopSettings,
) -> Selection:
    """Calibration level, then greedy selection of effects on ``obs``; see the module docstring."""
    folds = make_folds(obs, settings)
    scheme = (
        "leave-one-out"
        if obs.n <= settings.max_loo
        else f"{len(folds)}-fold, condition groups stratified by owner (seed {settings.seed})"
    )
    not_applicable = []
    pool = []
    for e in candidates:
        why = e.applicable(obs)
        if why is None:
            pool.append(e)
        else:
            not_applicable.append((e.name, e.category, why))
    model, base_fit, base_cv, cal_log = _choose_calibration(obs, model, folds, settings)
    current: list[Effect] = []
    cur_fit, cur_cv = base_fit, base_cv
    trials: list[Trial] = []
    checks: list[FormCheck] = []
    stop = "no applicable effect"
    rnd = 0
    while pool and len(current) < settings.max_effects:
        rnd += 1
        cur_err = error(cur_cv, obs)
        p_noise = noise_p(obs, cur_cv)
        scores = trace_scores(model, current, cur_fit, pool, obs)
        ranked = sorted(pool, key=lambda e: -scores[e.name][0])
        start = dict(zip(cur_fit.names, cur_fit.theta, strict=True))
        passing: list[tuple[Effect, Fit, np.ndarray, float, int]] = []
        for rank, e in enumerate(ranked):
            score, note = scores[e.name]
            if score < settings.min_trace_score or rank >= settings.max_refits:
                why = (
                    f"trace score {score:.3g} < {settings.min_trace_score:g}: not refitted"
                    if score < settings.min_trace_score
                    else f"trace score {score:.3g}: not among the {settings.max_refits} refitted"
                )
                why = f"{note}; {why}" if note else why
                trials.append(
                    Trial(rnd, e.name, e.category, score, *(math.nan,) * 4, {}, False, why)
                )
                continue
            ext = [*current, e]
            f = fit(model, ext, obs, start)
            cv = cross_validate(model, ext, obs, folds, start)
            cv_err = error(cv, obs)
            dz = paired_z(obs, cur_cv, cv)
            d_ic = f.aicc - cur_fit.aicc
            k0 = len(f.names) - len(e.parameters)
            pars = {
                n: (float(v), float(s))
                for n, v, s in zip(f.names[k0:], f.theta[k0:], f.std[k0:], strict=True)
            }
            ok, why = accept(settings, cur_err, cv_err, dz, d_ic, p_noise)
            if ok:
                bad = e.implausible(obs, f.theta[k0:])
                if bad:
                    ok, why = False, f"implausible: {bad}; {why}"
            if note:
                why = f"{note}; {why}"
            in_sample = error(f.predicted, obs)
            trials.append(
                Trial(
                    rnd,
                    e.name,
                    e.category,
                    score,
                    in_sample,
                    cv_err,
                    d_ic,
                    dz,
                    pars,
                    False,
                    why,
                    ok,
                )
            )
            if ok:
                passing.append((e, f, cv, cv_err, len(trials) - 1))
        if not passing:
            stop = f"round {rnd}: no effect passes the held-out, plausibility and AICc checks"
            break
        best = min(passing, key=lambda t: t[3])
        non_physical = [t for t in passing if not t[0].physical]
        if best[0].physical and non_physical:
            alt = min(non_physical, key=lambda t: t[3])
            if not best[3] < (1.0 - settings.physical_margin) * alt[3]:
                best = alt
        e, cur_fit, cur_cv, _, idx = best
        for _, _, _, _, j in passing:
            t = trials[j]
            if j == idx:
                trials[j] = replace(t, accepted=True, reason=f"added: {t.reason}")
            else:
                trials[j] = replace(t, reason=f"passes, but {e.name} was added in this round")
        current.append(e)
        pool.remove(e)
        check = _form_check(obs, cur_fit, e, settings)
        if check is not None:
            checks.append(check)
        stop = "all applicable effects added" if not pool else f"maximum of {len(current)} effects"
    return Selection(
        model=model,
        calibration_level=calibration_level(model),
        calibration_trials=tuple(cal_log),
        base_fit=base_fit,
        base_cv=base_cv,
        added=tuple(current),
        fit=cur_fit,
        cv=cur_cv,
        trials=tuple(trials),
        not_applicable=tuple(not_applicable),
        form_checks=tuple(checks),
        stop_reason=stop,
        cv_scheme=scheme,
    )


def make_outer_folds(obs: Observations, settings: LoopSettings) -> tuple[list[np.ndarray], str]:
    """Test index sets of the outer cross-validation and the scheme's description.

    With at least ``min_outer_materials`` materials, whole materials are held out (seeded
    shuffle, dealt to ``outer_folds`` folds), so that a claim must transfer to a new material;
    a material with a calibrated property of its own (an unmeasured porosity) then has no
    held-out prediction. With fewer materials, the inner scheme (:func:`make_folds`) with
    ``outer_folds`` folds; so too where calibration parameters belong to cases (descent
    profiles: a held-out case would have no mean velocity).
    """
    mats = list(dict.fromkeys(obs.materials))
    rng = np.random.default_rng(settings.seed + 1)
    # whole materials only where the calibration parameters are not per case (profiles)
    if len(mats) >= settings.min_outer_materials and not obs.owners:
        k = min(settings.outer_folds, len(mats))
        order = rng.permutation(len(mats))
        fold_of = {mats[i]: j % k for j, i in enumerate(order)}
        folds = [
            np.array([i for i, m in enumerate(obs.materials) if fold_of[m] == f]) for f in range(k)
        ]
        return [
            f for f in folds if f.size
        ], f"{k}-fold, whole materials held out (seed {settings.seed})"
    inner = LoopSettings(
        max_loo=settings.max_loo, n_folds=settings.outer_folds, seed=settings.seed + 1
    )
    folds = make_folds(obs, inner)
    if obs.n <= settings.max_loo:
        return folds, "leave-one-out"
    return folds, f"{len(folds)}-fold, condition groups stratified by owner (seed {settings.seed})"


@dataclass(frozen=True)
class LoopResult:
    """Outcome of the loop for one quantity.

    ``baseline_cv`` and ``final_cv`` are the outer held-out predictions (the selection
    repeated in each outer fold); ``inner_baseline_cv`` and ``inner_final_cv`` those of the
    selection's own check on all points.
    """

    quantity: str
    unit: str
    obs: Observations
    settings: LoopSettings
    cv_scheme: str
    outer_scheme: str
    selection: Selection
    baseline_fit: Fit
    final_fit: Fit
    baseline_cv: np.ndarray
    final_cv: np.ndarray
    inner_baseline_cv: np.ndarray
    inner_final_cv: np.ndarray
    added: tuple[Effect, ...]
    trials: tuple[Trial, ...]
    not_applicable: tuple[tuple[str, str, str], ...]
    structure_before: tuple[Dependence, ...]
    structure_after: tuple[Dependence, ...]
    stop_reason: str
    noise_chi2_p_before: float
    noise_chi2_p_after: float
    fold_selections: tuple[tuple[str, ...], ...]
    unexplained: tuple[Unexplained, ...]
    unexplained_reason: str
    discrepancy: Discrepancy | None
    notes: tuple[str, ...] = field(default=())

    @property
    def error_before(self) -> float:
        """In-sample error of the calibrated baseline."""
        return error(self.baseline_fit.predicted, self.obs)

    @property
    def error_after(self) -> float:
        """In-sample error of the final model."""
        return error(self.final_fit.predicted, self.obs)

    @property
    def cv_error_before(self) -> float:
        """Outer held-out error of the baseline."""
        return error(self.baseline_cv, self.obs)

    @property
    def cv_error_after(self) -> float:
        """Outer held-out error of the selection (repeated in each outer fold)."""
        return error(self.final_cv, self.obs)

    @property
    def inner_cv_error_before(self) -> float:
        """Held-out error of the baseline in the selection's own check on all points."""
        return error(self.inner_baseline_cv, self.obs)

    @property
    def inner_cv_error_after(self) -> float:
        """Held-out error of the selected model in the selection's own check on all points."""
        return error(self.inner_final_cv, self.obs)

    def parameters(self) -> dict[str, tuple[float, float]]:
        """All fitted parameters of the final model: name -> (value, std)."""
        f = self.final_fit
        return {n: (float(v), float(s)) for n, v, s in zip(f.names, f.theta, f.std, strict=True)}


def run_loop(
    obs: Observations,
    model: QuantityModel,
    candidates: Sequence[Effect],
    settings: LoopSettings | None = None,
) -> LoopResult:
    """Select on all points, repeat the selection in each outer fold, judge what remains."""
    settings = settings or LoopSettings()
    sel = select(obs, model, candidates, settings)
    outer, outer_scheme = make_outer_folds(obs, settings)
    before = np.full(obs.n, math.nan)
    after = np.full(obs.n, math.nan)
    chosen: list[tuple[str, ...]] = []
    for test in outer:
        train = np.setdiff1d(np.arange(obs.n), test)
        if train.size == 0:
            continue
        tr, te = obs.subset(train), obs.subset(test)
        if settings.nested:
            s = select(tr, model, candidates, settings)
            m, effects, f_base, f_sel = s.model, s.added, s.base_fit, s.fit
        else:
            m, effects = sel.model, sel.added
            f_base, f_sel = fit(m, [], tr), fit(m, list(effects), tr)
        before[test] = held_out_prediction(m, [], f_base, te)
        after[test] = held_out_prediction(m, list(effects), f_sel, te)
        chosen.append((f"calibration:{calibration_level(m)}",) + tuple(e.name for e in effects))
    disc = discrepancy_check(obs, after, settings)
    found, why = unexplained(obs, after, settings, disc)
    return LoopResult(
        quantity=obs.quantity,
        unit=obs.unit,
        obs=obs,
        settings=settings,
        cv_scheme=sel.cv_scheme,
        outer_scheme=outer_scheme + ("" if settings.nested else ", selection not repeated"),
        selection=sel,
        baseline_fit=sel.base_fit,
        final_fit=sel.fit,
        baseline_cv=before,
        final_cv=after,
        inner_baseline_cv=sel.base_cv,
        inner_final_cv=sel.cv,
        added=sel.added,
        trials=sel.trials,
        not_applicable=sel.not_applicable,
        structure_before=tuple(residual_structure(obs, sel.base_fit.predicted)),
        structure_after=tuple(residual_structure(obs, sel.fit.predicted)),
        stop_reason=sel.stop_reason,
        noise_chi2_p_before=noise_p(obs, before),
        noise_chi2_p_after=noise_p(obs, after),
        fold_selections=tuple(chosen),
        unexplained=found,
        unexplained_reason=why,
        discrepancy=disc,
        notes=obs.notes,
    )


__all__ = [
    "FormCheck",
    "LoopResult",
    "Selection",
    "Trial",
    "calibration_variants",
    "make_outer_folds",
    "run_loop",
    "select",
]

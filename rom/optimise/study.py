"""Surrogate-backed process optimisation with optuna, every optimum verified by the full solver.

Objectives (``--objective``, several give a Pareto front):

- ``uniformity`` : coefficient of variation (std / mean over the folded x grid) of the descent
  profile at one evaluation level (``level``), minimised: uniform descent;
- ``throughput`` : bulk discharge, maximised, or ``|Q - Q*| / Q*`` minimised with a target;
- ``pressure_drop`` : the gas pressure drop, minimised;
- ``rtd_cv`` : residence-time coefficient of variation, minimised.

A pressure-drop limit (``dp_max_Pa``) is a constraint (optuna's ``constraints_func``). The study
lives in optuna's RDB storage (SQLite by default, any RDB URL for several workers).

Verification: each reported optimum is solved with the full solver (the training data's solver,
numerics and base case). The surrogate's interval for an objective is the spread of the
objective over the ensemble members times the conformal factor of the underlying output. If the
solver lies outside that interval the point is added to the training data, the surrogate is
retrained and the study is run again (a simple active-learning loop) until they agree or the
budget of rounds ends; the report says which.

Studies are named from the model (SHA-256 of its files), the whole goal and the seed, so a
second model or another goal never continues a study of the first. Running the same request
again into the same storage resumes its study and says so; the study then gets only the trials
still missing to ``trials`` (a rerun finds the same optimum instead of adding trials). The
search stays inside the surrogate's training box: fixed values outside it are refused, and a
trial the model flags as out of domain is recorded as such.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rom.errors import OptimiseError
from rom.provenance import write_json
from rom.surrogate.check import primary_output, training_spec
from rom.surrogate.ensemble import Surrogate, SurrogateError, TrainConfig, member_outputs, train
from rom.sweeps.solvers import get_solver
from rom.sweeps.store import OK, Dataset

OBJECTIVES = ("uniformity", "throughput", "pressure_drop", "rtd_cv")


@dataclass(frozen=True)
class Goal:
    """What to optimise: objectives, constraint, search space."""

    objectives: tuple[str, ...] = ("uniformity",)
    level: str = "level_1"
    target_throughput_m3_s: float | None = None
    dp_max_Pa: float | None = None
    vary: tuple[str, ...] = ()
    fixed: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        t = self.target_throughput_m3_s
        if t is not None and not (math.isfinite(t) and t > 0.0):
            raise OptimiseError(f"target throughput {t!r} m3/s: a positive finite value is needed")
        dp = self.dp_max_Pa
        if dp is not None and not (math.isfinite(dp) and dp > 0.0):
            raise OptimiseError(f"dp_max_Pa = {dp!r}: a positive finite pressure drop is needed")
        for name, v in self.fixed:
            if not math.isfinite(v):
                raise OptimiseError(f"fixed {name} = {v!r}: a finite value is needed")
        if not self.objectives:
            raise OptimiseError(f"no objective given; choose from {', '.join(OBJECTIVES)}")

    def key(self) -> str:
        """Content hash of the whole goal (objectives, level, target, limit, search space)."""
        doc = {
            "objectives": list(self.objectives),
            "level": self.level,
            "target_throughput_m3_s": self.target_throughput_m3_s,
            "dp_max_Pa": self.dp_max_Pa,
            "vary": sorted(self.vary),
            "fixed": sorted([n, repr(float(v))] for n, v in self.fixed),
        }
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()

    def directions(self) -> list[str]:
        out = []
        for o in self.objectives:
            maximise = o == "throughput" and self.target_throughput_m3_s is None
            out.append("maximize" if maximise else "minimize")
        return out


def _output_for(model: Surrogate, kind: str) -> str:
    names = model.outputs
    if kind == "profile":
        return primary_output(model)
    candidates = {
        "throughput": ("discharge_m3_s",),
        "pressure_drop": ("dp_total_Pa", "dp_per_m_Pa_m"),
        "rtd_cv": ("rtd_cv",),
    }[kind]
    for c in candidates:
        if c in names:
            return c
    raise OptimiseError(
        f"objective {kind!r} needs one of the outputs {candidates}; the model has {names}"
    )


def objective_values(
    goal: Goal, outputs: dict[str, np.ndarray], level_index: int, names: dict[str, str]
) -> np.ndarray:
    """Objective values (n, k) from output arrays (n, ...)."""
    cols = []
    for o in goal.objectives:
        if o == "uniformity":
            prof = outputs[names["profile"]][:, level_index, :]
            mean = np.nanmean(prof, axis=1)
            cols.append(np.nanstd(prof, axis=1) / mean)
        elif o == "throughput":
            q = outputs[names["throughput"]].reshape(-1)
            t = goal.target_throughput_m3_s
            cols.append(q if t is None else np.abs(q - t) / t)
        elif o == "pressure_drop":
            cols.append(outputs[names["pressure_drop"]].reshape(-1))
        else:
            cols.append(outputs[names["rtd_cv"]].reshape(-1))
    return np.column_stack(cols)


@dataclass
class Optimum:
    """One reported optimum with its verification."""

    params: dict[str, float]
    surrogate: list[float]
    interval: list[list[float]]
    solver: list[float] | None = None
    agrees: bool | None = None
    dp: float | None = None
    feasible_solver: bool | None = None
    #: why the full solver gave no result at this optimum (then it is unverified)
    solver_error: str | None = None


@dataclass
class OptimiseResult:
    """Everything the optimisation found and checked, round by round."""

    goal: Goal
    rounds: list[dict[str, object]] = field(default_factory=list)
    optima: list[Optimum] = field(default_factory=list)
    converged: bool = False
    model_dir: str = ""

    def to_json(self) -> dict[str, object]:
        return {
            "objectives": list(self.goal.objectives),
            "directions": self.goal.directions(),
            "level": self.goal.level,
            "dp_max_Pa": self.goal.dp_max_Pa,
            "target_throughput_m3_s": self.goal.target_throughput_m3_s,
            "verified_and_agreeing": self.converged,
            "rounds": self.rounds,
            "optima": [o.__dict__ for o in self.optima],
            "model_dir": self.model_dir,
        }


class _Problem:
    """Surrogate evaluation of objectives, constraint and intervals for a goal."""

    def __init__(self, model: Surrogate, goal: Goal) -> None:
        self.model, self.goal = model, goal
        sp = model.space
        if sp.categorical:
            cats = ", ".join(n for n, _ in sp.categorical)
            raise OptimiseError(
                f"the model has categorical inputs ({cats}); optimisation searches numeric "
                f"inputs only: train a model per material"
            )
        bounds = dict(zip(sp.numeric, zip(sp.low, sp.high, strict=True), strict=True))
        vary = goal.vary or tuple(n for n in sp.numeric if n not in dict(goal.fixed))
        for n in (*vary, *dict(goal.fixed)):
            if n not in sp.names:
                raise OptimiseError(f"parameter {n!r} is not a model input ({', '.join(sp.names)})")
        for n, v in goal.fixed:
            lo, hi = bounds[n]
            tol = 1e-9 * max(abs(lo), abs(hi), 1.0)
            if not lo - tol <= v <= hi + tol:
                raise OptimiseError(
                    f"fixed {n} = {v:.6g} lies outside the surrogate's training box "
                    f"[{lo:.6g}, {hi:.6g}]: the model would extrapolate; fix it inside the box "
                    f"or train on data that covers it"
                )
        if not vary:
            raise OptimiseError("nothing to vary: every model input is fixed")
        self.bounds = {n: bounds[n] for n in vary}
        self.fixed = {
            n: dict(goal.fixed).get(n, 0.5 * (bounds[n][0] + bounds[n][1]))
            for n in sp.numeric
            if n not in self.bounds
        }
        self.names = {"profile": primary_output(model)}
        for o in goal.objectives:
            if o not in OBJECTIVES:
                raise OptimiseError(f"objective {o!r} is not one of {', '.join(OBJECTIVES)}")
            if o != "uniformity":
                self.names[o] = _output_for(model, o)
        if goal.dp_max_Pa is not None:
            self.names["pressure_drop"] = _output_for(model, "pressure_drop")
        self.level_index = self._level_index()

    def _level_index(self) -> int:
        if "uniformity" not in self.goal.objectives:
            return 0
        profile = self.names["profile"]
        if len(self.model.heads[profile].codec.shape) != 2:
            raise OptimiseError(
                f"objective uniformity needs descent profiles per level; the model's outputs "
                f"are {', '.join(self.model.outputs)}"
            )
        spec = training_spec(self.model)
        levels = getattr(spec.case.geometry, "evaluation_levels", None)
        if not levels:
            raise OptimiseError("objective uniformity needs a shaft case with evaluation levels")
        names = [lv.name for lv in levels]
        if self.goal.level not in names:
            raise OptimiseError(f"level {self.goal.level!r} is not one of {', '.join(names)}")
        return names.index(self.goal.level)

    def inputs(self, params: dict[str, float]) -> dict[str, np.ndarray]:
        return {n: np.array([v]) for n, v in {**self.fixed, **params}.items()}

    def in_domain(self, params: dict[str, float]) -> bool:
        """Whether the model's domain guard accepts the point (fixed values included)."""
        _, inside = self.model.space.encode(self.inputs(params))
        return bool(inside.all())

    def evaluate(self, params: dict[str, float]) -> tuple[np.ndarray, np.ndarray, float | None]:
        """Objectives (k,), their interval (k, 2), pressure drop (if constrained)."""
        x, _ = self.model.space.encode(self.inputs(params))
        members = member_outputs(self.model, x)  # output -> (members, 1, ...)
        n_members = next(iter(members.values())).shape[0]
        per_member = np.stack(
            [
                objective_values(
                    self.goal, {k: v[m] for k, v in members.items()}, self.level_index, self.names
                )[0]
                for m in range(n_members)
            ]
        )
        mean = per_member.mean(axis=0)
        qs = np.array([self.model.heads[self._output_of(o)].q for o in self.goal.objectives])
        half = qs * per_member.std(axis=0, ddof=1)
        dp = None
        if self.goal.dp_max_Pa is not None:
            dp = float(np.mean(members[self.names["pressure_drop"]]))
        return mean, np.column_stack([mean - half, mean + half]), dp

    def _output_of(self, objective: str) -> str:
        return self.names["profile"] if objective == "uniformity" else self.names[objective]


def study_name(model_key: str, goal: Goal, seed: int, rnd: int) -> str:
    """Name of a study: objectives, then hashes of the goal (with the seed) and of the model."""
    goal_key = hashlib.sha256(f"{goal.key()}|seed={seed}".encode()).hexdigest()
    return f"shaftrom-{'-'.join(goal.objectives)}-g{goal_key[:12]}-m{model_key[:12]}-round{rnd}"


def model_files_sha256(folder: str | Path) -> str:
    """One SHA-256 over a model folder's model.json and weights.pt."""
    from rom.provenance import file_sha256

    folder = Path(folder)
    parts = [file_sha256(folder / n) for n in ("model.json", "weights.pt")]
    return hashlib.sha256("".join(parts).encode()).hexdigest()


def _create_study(name: str, storage: str, directions: list[str], sampler: object):
    import optuna

    try:
        return optuna.create_study(
            study_name=name,
            storage=storage,
            directions=directions,
            sampler=sampler,
            load_if_exists=True,
        )
    except (ImportError, ValueError, TypeError, OSError, KeyError) as exc:
        raise OptimiseError(f"--storage {storage}: cannot open the study ({exc})") from exc
    except Exception as exc:
        # SQLAlchemy's errors share no base with the built-in ones
        if type(exc).__module__.startswith(("sqlalchemy", "optuna")):
            raise OptimiseError(f"--storage {storage}: cannot open the study ({exc})") from exc
        raise


def _study(
    model: Surrogate,
    goal: Goal,
    rnd: int,
    storage: str,
    seed: int,
    trials: int,
    model_key: str,
    log: Callable[[str], None] = print,
):
    """Run one optuna study on the surrogate; return the study and the problem."""
    import optuna

    prob = _Problem(model, goal)
    directions = goal.directions()
    multi = len(directions) > 1
    if multi:
        sampler = optuna.samplers.NSGAIISampler(seed=seed + rnd)
    else:
        sampler = optuna.samplers.TPESampler(seed=seed + rnd)
    name = study_name(model_key, goal, seed, rnd)
    study = _create_study(name, storage, directions, sampler)
    done = sum(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials)
    if study.trials:
        log(
            f"resuming the existing study {name} ({done} of {trials} trials done, "
            f"{len(study.trials)} recorded) in {storage}"
        )

    def objective(trial: optuna.Trial) -> float | tuple[float, ...]:
        params = {n: trial.suggest_float(n, lo, hi) for n, (lo, hi) in prob.bounds.items()}
        mean, interval, dp = prob.evaluate(params)
        limit = goal.dp_max_Pa
        violation = dp - limit if limit is not None and dp is not None else 0.0
        if limit is not None:
            trial.set_constraint("pressure_drop_above_limit_Pa", violation)
        # one attribute write per trial: each write is a database round trip
        trial.set_user_attr(
            "eval",
            {
                "constraint": [violation],
                "interval": interval.tolist(),
                "dp": dp,
                "in_domain": prob.in_domain(params),
            },
        )
        return tuple(float(v) for v in mean) if multi else float(mean[0])

    if trials > done:
        study.optimize(objective, n_trials=trials - done, show_progress_bar=True)
    return study, prob


def optimise(
    model_dir: str | Path,
    goal: Goal,
    out: str | Path,
    *,
    trials: int = 200,
    storage: str | None = None,
    seed: int = 0,
    rounds: int = 3,
    dataset: str | Path | None = None,
    n_verify: int = 3,
    log: Callable[[str], None] = print,
) -> OptimiseResult:
    """Optimise on the surrogate, verify with the full solver, retrain where they disagree."""
    import optuna

    from rom.sweeps.store import load_dataset

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    storage = storage or f"sqlite:///{(out / 'study.db').resolve()}"
    model = Surrogate.load(model_dir)
    model_key = model_files_sha256(model_dir)
    _Problem(model, goal)  # refuse a goal that does not fit the model before any study opens
    result = OptimiseResult(goal=goal, model_dir=str(model_dir))
    data = load_dataset(dataset) if dataset is not None else None
    for rnd in range(1, rounds + 1):
        study, prob = _study(model, goal, rnd, storage, seed, trials, model_key, log)
        chosen = _best_feasible(study, goal, n_verify)
        optima = [
            Optimum(
                dict(t.params),
                list(t.values),
                t.user_attrs["eval"]["interval"],
                dp=t.user_attrs["eval"]["dp"],
            )
            for t in chosen
        ]
        new_points = _verify(model, prob, optima)
        agree = all(o.agrees for o in optima)
        result.rounds.append(
            {
                "round": rnd,
                "trials": len(study.trials),
                "study": study.study_name,
                "optima": [o.__dict__ for o in optima],
                "all_agree": agree,
            }
        )
        _plots(study, goal, out, rnd)
        verdict = "agrees with" if agree else "disagrees with"
        failed = [o for o in optima if o.solver_error is not None]
        log(
            f"round {rnd}: {len(optima) - len(failed)} optimum/optima verified; "
            f"solver {verdict} the surrogate"
        )
        for o in failed:
            log(f"  unverified (the solver failed there): {o.params}: {o.solver_error}")
        result.optima = optima
        if agree:
            result.converged = True
            break
        if data is None:
            log("no --dataset given: cannot add the disagreeing points and retrain; stopping")
            break
        data = _augment(data, new_points)
        base_hash = model.meta["training"]["dataset_hash"]
        model = train(
            data,
            config=TrainConfig(**model.meta["config"]),
            dataset_hash=f"{base_hash}+verified{rnd}",
        )
        model_dir = out / f"model_round{rnd + 1}"
        model.save(model_dir)
        model_key = model_files_sha256(model_dir)
        result.model_dir = str(model_dir)
        log(f"retrained with {len(new_points)} verified point(s) -> {model_dir}")
    write_json(out / "optimise.json", result.to_json(), default=float)
    return result


def _best_feasible(study, goal: Goal, n_verify: int) -> list:
    """Best feasible trial (one objective) or up to n_verify of the feasible Pareto front."""
    done = [t for t in study.trials if t.values is not None]
    feasible = [
        t
        for t in done
        if max(t.user_attrs["eval"]["constraint"]) <= 0.0
        and t.user_attrs["eval"].get("in_domain", True)
    ]
    if not feasible:
        raise OptimiseError("no trial satisfies the pressure-drop constraint; relax dp_max_Pa")
    sign = np.array([1.0 if d == "minimize" else -1.0 for d in goal.directions()])
    vals = np.array([t.values for t in feasible]) * sign
    if len(sign) == 1:
        return [feasible[int(np.argmin(vals[:, 0]))]]
    front = [
        t
        for i, t in enumerate(feasible)
        if not np.any(np.all(vals <= vals[i], axis=1) & np.any(vals < vals[i], axis=1))
    ]
    return _spread(front, n_verify)


def _spread(trials: list, n: int) -> list:
    """Up to n Pareto trials spread along the first objective (repeated parameters once)."""
    unique = {tuple(sorted(t.params.items())): t for t in trials}
    trials = sorted(unique.values(), key=lambda t: t.values[0])
    if len(trials) <= n:
        return trials
    idx = np.unique(np.linspace(0, len(trials) - 1, n).round().astype(int))
    return [trials[i] for i in idx]


def _verify(model: Surrogate, prob: _Problem, optima: list[Optimum]) -> list[tuple[dict, dict]]:  # noqa: E501
    """Solve each optimum with the full solver; return (inputs, outputs) of the disagreeing ones."""
    spec = training_spec(model)
    solver = get_solver(spec.solver)
    numerics = dict(spec.numerics)
    disagree = []
    for o in optima:
        point = {**prob.fixed, **o.params}
        case = spec.case_for(point)
        try:
            sol = solver.solve(case, numerics, seed=0).values
        except Exception as exc:  # noqa: BLE001 - a solver failure leaves this optimum unverified
            o.solver_error = f"{type(exc).__name__}: {exc}"
            o.agrees = None
            continue
        vals = objective_values(
            prob.goal, {k: v[None, ...] for k, v in sol.items()}, prob.level_index, prob.names
        )[0]
        o.solver = [float(v) for v in vals]
        lo = np.array([iv[0] for iv in o.interval])
        hi = np.array([iv[1] for iv in o.interval])
        o.agrees = bool(np.all((vals >= lo) & (vals <= hi)))
        if prob.goal.dp_max_Pa is not None:
            dp = float(np.mean(sol[prob.names["pressure_drop"]]))
            o.feasible_solver = dp <= prob.goal.dp_max_Pa
        if not o.agrees:
            disagree.append((point, sol))
    return disagree


def _augment(ds: Dataset, points: list[tuple[dict, dict]]) -> Dataset:
    """A copy of ``ds`` with verified samples appended (status ok)."""
    from dataclasses import replace

    if not points:
        return ds
    k = len(points)
    inputs = {
        n: np.concatenate([v, np.array([p[n] for p, _ in points], dtype=v.dtype)])
        for n, v in ds.inputs.items()
    }
    outputs = {
        n: np.concatenate([v, np.stack([np.asarray(o[n], dtype=float) for _, o in points])])
        for n, v in ds.outputs.items()
    }

    def grow(a: np.ndarray, fill: object) -> np.ndarray:
        return np.concatenate([a, np.array([fill] * k, dtype=a.dtype)])

    return replace(
        ds,
        inputs=inputs,
        outputs=outputs,
        status=grow(ds.status, OK),
        error=grow(ds.error, ""),
        wall_s=grow(ds.wall_s, math.nan),
        host=grow(ds.host, ""),
        case_hash=grow(ds.case_hash, ""),
        seed=grow(ds.seed, 0),
        provenance=grow(ds.provenance, '{"verified": true}'),
    )


def _plots(study, goal: Goal, out: Path, rnd: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = [t for t in study.trials if t.values is not None]
    if not done:
        return
    vals = np.array([t.values for t in done])
    feas = np.array([max(t.user_attrs["eval"]["constraint"]) <= 0.0 for t in done])
    k = vals.shape[1]
    fig, axes = plt.subplots(1, 2 if k > 1 else 1, figsize=(11 if k > 1 else 6, 4.2), squeeze=False)
    ax = axes[0][0]
    ax.plot(np.flatnonzero(feas), vals[feas, 0], ".", label="feasible")
    ax.plot(np.flatnonzero(~feas), vals[~feas, 0], "x", color="0.6", label="violates dp limit")
    best = (np.minimum if goal.directions()[0] == "minimize" else np.maximum).accumulate(
        np.where(feas, vals[:, 0], np.inf if goal.directions()[0] == "minimize" else -np.inf)
    )
    ax.plot(best, "r-", label="best so far")
    ax.set_xlabel("trial")
    ax.set_ylabel(goal.objectives[0])
    ax.set_title(f"optimisation history (round {rnd})")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    if k > 1:
        ax = axes[0][1]
        ax.plot(vals[feas, 0], vals[feas, 1], ".", alpha=0.5, label="trials")
        front = np.array([t.values for t in _best_feasible(study, goal, len(study.trials))])
        ax.plot(front[:, 0], front[:, 1], "ro", label="Pareto front")
        ax.set_xlabel(goal.objectives[0])
        ax.set_ylabel(goal.objectives[1])
        ax.set_title("Pareto front")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / f"optimisation_round{rnd}.png", dpi=110)
    plt.close(fig)


__all__ = ["OBJECTIVES", "Goal", "OptimiseError", "OptimiseResult", "SurrogateError", "optimise"]

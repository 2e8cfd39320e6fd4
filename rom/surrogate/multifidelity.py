"""Multi-fidelity surrogates: a low-fidelity model corrected by a few high-fidelity samples.

A :class:`MultiFidelityModel` predicts the outputs of an expensive (high-fidelity) solver from
a cheap (low-fidelity) predictor ``f_L`` and a small high-fidelity dataset. Per output it
compares three candidates by outer cross-validation on the high-fidelity samples:

- ``lo_only``: the low-fidelity prediction as is (mapped onto the high-fidelity grid);
- ``hi_only``: a model of the high-fidelity samples alone, the better (by the same outer CV) of
  two routes: ridge regression of POD coefficients (``ridge``) and the network of
  :mod:`rom.surrogate` (``net``: POD design for profiles, direct for scalars);
- ``correction``: the linear auto-regressive form of Kennedy & O'Hagan (Biometrika 87 (2000) 1,
  doi:10.1093/biomet/87.1.1), ``y_H(x) = rho f_L(x) + delta(x)``: ``rho`` by least squares
  per output, ``delta`` by ridge regression of the POD coefficients of the residuals
  ``y_H - rho f_L`` on standardised inputs with linear or quadratic features, the penalty and
  the degree chosen per mode by generalised cross-validation (Golub, Heath & Wahba,
  Technometrics 21 (1979) 215, doi:10.1080/00401706.1979.10489751).

The score of a candidate is the median relative L2 error over the held-out samples of K-fold
cross-validation (leave-one-out for tiny sets). The correction *pays* when its score is below
``(1 - margin)`` times the better of the other two; otherwise the model keeps the better of
``lo_only`` and ``hi_only`` and says so. When ``hi_only`` is chosen from its two routes by the
same outer CV its score is slightly optimistic, which makes ``pays`` conservative.

Inputs of the low-fidelity model are linked to the high-fidelity data explicitly
(:class:`InputLink`): a high-fidelity input of the same name, a fixed value, or a scalar
high-fidelity *output* (e.g. the discharge, which the FEM imposes but a DEM predicts). An output
that feeds a low-fidelity input is itself predicted ``hi_only``, and in the cross-validation the
held-out samples see its held-out prediction, never the true value.

Intervals are split-conformal on the cross-validation residuals of the chosen candidate
(CV+-style, pooled over the points of an output with a per-point scale: Barber et al., Ann.
Statist. 49 (2021) 486, doi:10.1214/20-AOS1965). An input-domain guard flags predictions
outside the high-fidelity training box, or outside the low-fidelity model's own domain, and
warns. A saved model is a folder: ``mf.json`` (everything but network weights, no pickle), the
low-fidelity model's path and SHA-256, and ``hi_net/`` (a saved :class:`Surrogate`) when a
network route was chosen.
"""

from __future__ import annotations

import json
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rom.surrogate.candidates import (
    conformal_scale,
    finite_mask,
    fit_net,
    fit_ridge,
    lo_at,
    net_mean,
    place,
    residual,
    sample_errors,
)
from rom.surrogate.ensemble import (
    InputSpace,
    OutOfDomainWarning,
    Surrogate,
    TrainConfig,
    _Head,
    dataset_inputs,
)
from rom.surrogate.fidelity import (
    InputLink,
    LowFidelity,
    MultiFidelityError,
    SurrogateLow,
    apply_maps,
    axis_maps,
    link_inputs,
)
from rom.surrogate.ridge import RidgePOD
from rom.sweeps.store import OK, Dataset

MF_FORMAT = "shaftrom.multifidelity"
MF_VERSION = 1
CANDIDATES = ("lo_only", "hi_only", "correction")
HI_ROUTES = ("ridge", "net")
#: Fewest ok high-fidelity samples: a quadratic correction in a few inputs needs a handful,
#: and the cross-validation needs at least 5 training samples per fold.
MIN_HI_SAMPLES = 6
#: Fewest training samples of a fold for the network route (its member keeps a validation split).
MIN_NET_SAMPLES = 8


@dataclass(frozen=True)
class MFConfig:
    """Settings of a multi-fidelity fit (stored with the model).

    Attributes
    ----------
    folds : int
        Outer cross-validation folds; leave-one-out when there are at most ``loo_max`` samples.
    loo_max : int
        Largest sample count for leave-one-out.
    alpha : float
        Miscoverage of the intervals (0.1: 90 % intervals).
    margin : float
        Relative improvement over the best single-fidelity candidate for the correction to pay.
    max_modes : int
        Most POD modes of a ridge route; fewer when the variance is reached earlier.
    energy : float
        Share of the (residual) variance the kept POD modes capture.
    network : TrainConfig or None
        Settings of the network route of ``hi_only`` (None: ridge route only).
    routes : tuple of str
        The routes of ``hi_only`` and of the correction's ``delta`` to compare (of ``ridge``,
        ``net``).
    cv_members : int
        Networks per fold in the cross-validation of the network routes (the final model has
        ``network.members``). The default scores the deployed ensemble size, since single
        networks are noisier than the ensemble and can mislead the choice; 1 is faster.
    seed : int
        Seed of the fold split.
    """

    folds: int = 5
    loo_max: int = 20
    alpha: float = 0.1
    margin: float = 0.05
    max_modes: int = 16
    energy: float = 1.0 - 1e-8
    network: TrainConfig | None = field(
        default_factory=lambda: TrainConfig(
            members=5, width=32, depth=2, max_epochs=300, lbfgs_steps=50, patience=5, lr=1e-2
        )
    )
    routes: tuple[str, ...] = HI_ROUTES
    cv_members: int = 5
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.routes or set(self.routes) - set(HI_ROUTES):
            raise MultiFidelityError(
                f"routes = {self.routes}: give one or more of {', '.join(HI_ROUTES)}"
            )
        if self.routes == ("net",) and self.network is None:
            raise MultiFidelityError("routes = ('net',) needs network settings")
        if self.cv_members < 1:
            raise MultiFidelityError(f"cv_members = {self.cv_members} must be >= 1")
        if self.folds < 2:
            raise MultiFidelityError(f"folds = {self.folds}: cross-validation needs at least 2")
        if not 0.0 < self.alpha < 1.0:
            raise MultiFidelityError(f"alpha = {self.alpha} must lie in (0, 1)")
        if not 0.0 <= self.margin < 1.0:
            raise MultiFidelityError(f"margin = {self.margin} must lie in [0, 1)")
        if self.max_modes < 1 or not 0.0 < self.energy <= 1.0:
            raise MultiFidelityError("max_modes must be >= 1 and energy in (0, 1]")

    def to_json(self) -> dict[str, object]:
        d = asdict(self)
        d["network"] = None if self.network is None else asdict(self.network)
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> MFConfig:
        net = d.get("network")
        net_cfg = None if net is None else TrainConfig(**net)
        return cls(**{**d, "network": net_cfg, "routes": tuple(d["routes"])})


# --------------------------------------------------------------------------------------------
# The model
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MFPrediction:
    """Batched prediction of a multi-fidelity model: mean and conformal interval per output.

    ``candidate`` names what produced each output; ``in_domain[i]`` is False where sample ``i``
    lies outside the high-fidelity training box or the low-fidelity model's domain.
    """

    mean: dict[str, np.ndarray]
    lower: dict[str, np.ndarray]
    upper: dict[str, np.ndarray]
    in_domain: np.ndarray
    candidate: dict[str, str]


@dataclass
class _OutputModel:
    """One candidate of one output, fitted on all high-fidelity samples.

    ``route`` is the ``ridge``/``net`` route of a hi_only or correction candidate; ``mask`` the
    points the candidate predicts; ``maps`` the low -> high grid maps; ``q`` and ``scale`` the
    conformal quantile and per-point scale (mask.sum(),) of its CV residuals.
    """

    name: str
    shape: tuple[int, ...]
    unit: str
    candidate: str
    route: str
    mask: np.ndarray
    maps: list[list[int] | None] | None  # low -> high grid maps; None without a counterpart
    rho: float = 0.0
    ridge: RidgePOD | None = None
    q: float = 1.0
    scale: np.ndarray | None = None

    def to_json(self) -> dict[str, object]:
        return {
            "shape": list(self.shape),
            "unit": self.unit,
            "candidate": self.candidate,
            "route": self.route,
            "mask": self.mask.tolist(),
            "maps": self.maps,
            "rho": self.rho,
            "ridge": None if self.ridge is None else self.ridge.to_json(),
            "q": self.q,
            "scale": None if self.scale is None else self.scale.tolist(),
        }

    @classmethod
    def from_json(cls, name: str, d: dict[str, Any]) -> _OutputModel:
        mask = np.asarray(d["mask"], dtype=bool)
        ridge = None if d["ridge"] is None else RidgePOD.from_json(d["ridge"], int(mask.sum()))
        scale = None if d["scale"] is None else np.asarray(d["scale"], dtype=float)
        return cls(
            name,
            tuple(d["shape"]),
            d["unit"],
            d["candidate"],
            d["route"],
            mask,
            d["maps"],
            float(d["rho"]),
            ridge,
            float(d["q"]),
            scale,
        )


@dataclass
class MultiFidelityModel:
    """A fitted multi-fidelity model (see the module docstring); :func:`fit_multifidelity`.

    ``meta["scores"]`` holds, per output, the cross-validated errors of every candidate, the
    choice and whether the correction pays. ``candidates`` holds every candidate fitted on all
    high-fidelity samples (an output feeding the low fidelity has only ``hi_only``), ``chosen``
    the one :meth:`predict` uses by default.
    """

    low: LowFidelity
    space: InputSpace
    links: tuple[InputLink, ...]
    chosen: dict[str, str]
    candidates: dict[str, dict[str, _OutputModel]]
    hi_net: Surrogate | None = None
    config: MFConfig = field(default_factory=MFConfig)
    meta: dict[str, object] = field(default_factory=dict)

    @property
    def outputs(self) -> tuple[str, ...]:
        return tuple(self.chosen)

    @property
    def heads(self) -> dict[str, _OutputModel]:
        """The chosen candidate of every output."""
        return {k: self.candidates[k][c] for k, c in self.chosen.items()}

    def predict(
        self, inputs: dict[str, np.ndarray], *, candidate: str | None = None, warn: bool = True
    ) -> MFPrediction:
        """Predict every output for a batch of high-fidelity inputs (name -> (n,) array).

        Pure: the model is not changed. ``candidate`` (one of :data:`CANDIDATES`) overrides
        the choice for every output that has it (to compare the fidelities on new points).
        Samples outside the high-fidelity training box, or outside the low-fidelity model's
        domain where it is used, are flagged in ``MFPrediction.in_domain`` and reported with an
        :class:`OutOfDomainWarning`.
        """
        if candidate is not None and candidate not in CANDIDATES:
            raise MultiFidelityError(
                f"candidate = {candidate!r} is not one of {', '.join(CANDIDATES)}"
            )
        heads = {
            k: c.get(candidate, self.candidates[k][self.chosen[k]])
            if candidate
            else self.candidates[k][self.chosen[k]]
            for k, c in self.candidates.items()
        }
        x, inside = self.space.encode(inputs)
        n = len(x)
        mean: dict[str, np.ndarray] = {}
        feeding = {lk.name for lk in self.links if lk.source == "output"}
        order = sorted(heads, key=lambda k: k not in feeding)  # feeding outputs first
        lo_vals: dict[str, np.ndarray] | None = None
        for name in order:
            h = heads[name]
            if h.candidate == "hi_only":
                mean[name] = self._delta(h, x, n)
                continue
            if lo_vals is None:
                lo_vals, lo_inside = self.low.evaluate(_lo_inputs(self.links, inputs, mean, n))
                inside = inside & lo_inside
            assert h.maps is not None
            f = apply_maps(lo_vals[name], h.maps)
            if h.candidate == "lo_only":
                mean[name] = place(f.reshape(n, -1)[:, h.mask], h.mask, h.shape)
            else:
                base = place(h.rho * lo_at(f, h.mask), h.mask, h.shape)
                mean[name] = base + self._delta(h, x, n)
        if warn and not inside.all():
            warnings.warn(
                f"{int((~inside).sum())} of {len(inside)} inputs lie outside the training domain "
                f"(see MFPrediction.in_domain); their predictions are extrapolations",
                OutOfDomainWarning,
                stacklevel=2,
            )
        lower, upper = {}, {}
        for name, h in heads.items():
            assert h.scale is not None
            half = place(np.broadcast_to(h.q * h.scale, (n, h.scale.size)), h.mask, h.shape)
            lower[name], upper[name] = mean[name] - half, mean[name] + half
        used = {k: h.candidate + (f" ({h.route})" if h.route else "") for k, h in heads.items()}
        return MFPrediction(mean, lower, upper, inside, used)

    def _delta(self, h: _OutputModel, x: np.ndarray, n: int) -> np.ndarray:
        """The fitted part of a hi_only or correction head (n, *shape), NaN off its mask.

        Only the networks of the heads asked for are evaluated (features ``x`` of the same
        input space as the network heads).
        """
        if h.route == "net":
            assert self.hi_net is not None
            tag = h.name if h.candidate == "hi_only" else f"{h.name}@{h.candidate}"
            v = net_mean(self.hi_net.heads[tag], x).reshape(n, -1)[:, h.mask]
        else:
            assert h.ridge is not None
            v = h.ridge.predict(x)
        return place(v, h.mask, h.shape)

    # -- persistence ----------------------------------------------------------------------
    def save(self, folder: str | Path) -> Path:
        """Write ``mf.json`` (and ``hi_net/`` for network routes) into ``folder``."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        if self.hi_net is not None:
            self.hi_net.save(folder / "hi_net")
        doc = {
            "format": MF_FORMAT,
            "version": MF_VERSION,
            "low": self.low.identity(),
            "inputs": self.space.to_json(),
            "links": [lk.to_json() for lk in self.links],
            "config": self.config.to_json(),
            "chosen": self.chosen,
            "candidates": {
                k: {c: h.to_json() for c, h in cands.items()}
                for k, cands in self.candidates.items()
            },
            **self.meta,
        }
        text = json.dumps(doc, indent=1, allow_nan=False)
        (folder / "mf.json").write_text(text + "\n", encoding="utf-8")
        return folder

    @classmethod
    def load(cls, folder: str | Path, low: LowFidelity | None = None) -> MultiFidelityModel:
        """Load a saved model; its low-fidelity surrogate is reloaded from the stored path
        (checked against the stored SHA-256), or ``low`` is used after an identity check."""
        folder = Path(folder)
        try:
            doc = json.loads((folder / "mf.json").read_text(encoding="utf-8"))
        except FileNotFoundError as exc:
            raise MultiFidelityError(f"{folder} is not a saved multi-fidelity model") from exc
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise MultiFidelityError(f"{folder / 'mf.json'}: not valid UTF-8 JSON ({exc})") from exc
        if not isinstance(doc, dict):
            raise MultiFidelityError(f"{folder / 'mf.json'}: the document must be a JSON object")
        try:
            return cls._from_doc(folder, doc, low)
        except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
            if isinstance(exc, MultiFidelityError):
                raise
            raise MultiFidelityError(
                f"{folder / 'mf.json'}: missing or malformed field ({type(exc).__name__}: {exc})"
            ) from exc

    @classmethod
    def _from_doc(
        cls, folder: Path, doc: dict[str, Any], low: LowFidelity | None
    ) -> MultiFidelityModel:
        if doc.get("format") != MF_FORMAT or doc.get("version") != MF_VERSION:
            raise MultiFidelityError(
                f"{folder}: format {doc.get('format')} v{doc.get('version')} not readable"
            )
        ident = doc["low"]
        if low is None:
            if ident.get("kind") != "surrogate":
                raise MultiFidelityError(
                    f"{folder}: the low-fidelity model is a {ident.get('kind')} "
                    f"({ident.get('name', '')}); pass it as low="
                )
            path = Path(ident["path"])
            if not path.is_dir():
                raise MultiFidelityError(
                    f"{folder}: the low-fidelity surrogate {path} is gone; pass it as low="
                )
            low = SurrogateLow.from_folder(path)
        if low.identity() != ident:
            raise MultiFidelityError(
                f"{folder}: the low-fidelity model does not match the one it was fitted on "
                f"(stored {ident}, given {low.identity()})"
            )
        hi_net = Surrogate.load(folder / "hi_net") if (folder / "hi_net").is_dir() else None
        cands = {
            k: {c: _OutputModel.from_json(k, d) for c, d in cd.items()}
            for k, cd in doc["candidates"].items()
        }
        links = tuple(InputLink(**d) for d in doc["links"])
        skip = ("format", "version", "low", "inputs", "links", "config", "chosen", "candidates")
        return cls(
            low,
            InputSpace.from_json(doc["inputs"]),
            links,
            dict(doc["chosen"]),
            cands,
            hi_net,
            MFConfig.from_json(doc["config"]),
            {k: v for k, v in doc.items() if k not in skip},
        )


def _lo_inputs(
    links: tuple[InputLink, ...],
    inputs: dict[str, np.ndarray],
    outputs: dict[str, np.ndarray],
    n: int,
) -> dict[str, np.ndarray]:
    """The low-fidelity inputs of a batch from its high-fidelity inputs and outputs."""
    out = {}
    for lk in links:
        if lk.source == "input":
            out[lk.low] = np.asarray(inputs[lk.name]).reshape(n)
        elif lk.source == "output":
            out[lk.low] = np.asarray(outputs[lk.name], dtype=float).reshape(n)
        else:
            dtype = object if isinstance(lk.value, str) else float
            out[lk.low] = np.full(n, lk.value, dtype=dtype)
    return out


# --------------------------------------------------------------------------------------------
# Fitting
# --------------------------------------------------------------------------------------------


def _check_links(links: tuple[InputLink, ...], low: LowFidelity, hi: Dataset) -> None:
    got = [lk.low for lk in links]
    if sorted(got) != sorted(low.input_names):
        raise MultiFidelityError(
            f"input links cover {', '.join(got) or 'nothing'}; the low-fidelity model needs "
            f"each of {', '.join(low.input_names)} exactly once"
        )
    for lk in links:
        if lk.source == "input" and lk.name not in hi.inputs:
            raise MultiFidelityError(f"link {lk.low}: {lk.name} is not a high-fidelity input")
        elif lk.source == "output" and (lk.name not in hi.outputs or hi.outputs[lk.name].ndim != 1):
            raise MultiFidelityError(
                f"link {lk.low}: {lk.name} is not a scalar high-fidelity output"
            )
        elif lk.source == "fixed" and lk.value is None:
            raise MultiFidelityError(f"link {lk.low}: a fixed link needs a value")
        elif lk.source not in ("input", "output", "fixed"):
            raise MultiFidelityError(
                f"link {lk.low}: source {lk.source!r} is not one of input, output, fixed"
            )


def fit_multifidelity(
    low: LowFidelity,
    hi: Dataset,
    *,
    outputs: tuple[str, ...] | None = None,
    links: tuple[InputLink, ...] | None = None,
    fixed: dict[str, float | str] | None = None,
    config: MFConfig | None = None,
    rows: np.ndarray | None = None,
    dataset_hash: str = "",
    progress: Callable[[str], None] | None = None,
) -> MultiFidelityModel:
    """Compare lo_only, hi_only and the correction by outer CV; fit the best per output.

    Parameters
    ----------
    low : LowFidelity
        The low-fidelity predictor (e.g. :meth:`SurrogateLow.from_folder`).
    hi : Dataset
        High-fidelity samples (only the ok ones are used).
    outputs : tuple of str, optional
        Outputs to model (default: every high-fidelity output the low-fidelity model also has,
        plus those feeding its inputs); each must be one of those.
    links : tuple of InputLink, optional
        How the low-fidelity inputs are obtained (default: :func:`link_inputs` with ``fixed``).
    fixed : dict, optional
        Constant low-fidelity inputs for the default links.
    config : MFConfig, optional
        Settings.
    rows : array of int, optional
        Restrict to these high-fidelity sample indices.
    dataset_hash : str
        Hash of the high-fidelity file, stored for provenance.
    progress : callable, optional
        Receives one line per finished stage.
    """
    cfg = config or MFConfig()
    say = progress or (lambda s: None)
    ok = np.flatnonzero(hi.status == OK)
    if rows is not None:
        ok = np.intersect1d(ok, np.asarray(rows))
    if len(ok) < MIN_HI_SAMPLES:
        raise MultiFidelityError(
            f"{len(ok)} ok high-fidelity samples: at least {MIN_HI_SAMPLES} are needed to fit "
            f"and cross-validate a correction"
        )
    links = links if links is not None else link_inputs(low, hi, fixed=fixed)
    _check_links(links, low, hi)
    feeding = list(dict.fromkeys(lk.name for lk in links if lk.source == "output"))
    shared = [k for k in hi.outputs if k in low.output_shapes]
    names = tuple(outputs) if outputs else tuple(dict.fromkeys([*feeding, *shared]))
    for k in names:
        if k not in hi.outputs:
            raise MultiFidelityError(
                f"output {k} is not in the high-fidelity data ({', '.join(hi.outputs)})"
            )
        if k not in shared and k not in feeding:
            raise MultiFidelityError(
                f"output {k} has no low-fidelity counterpart (shared: {', '.join(shared) or 'none'}"
                f"); a plain surrogate (rom.surrogate.train) is the model for it"
            )
    if not [k for k in names if k not in feeding]:
        raise MultiFidelityError("no output to correct: every chosen output feeds the low fidelity")
    maps = {
        k: axis_maps(k, low.output_shapes[k], hi.outputs[k].shape[1:], low.grids, hi.grids)
        for k in names
        if k in shared
    }
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _fit(low, hi, ok, links, feeding, names, maps, cfg, dataset_hash, say)
    finally:
        torch.set_num_threads(threads)


def _fit(
    low: LowFidelity,
    hi: Dataset,
    ok: np.ndarray,
    links: tuple[InputLink, ...],
    feeding: list[str],
    names: tuple[str, ...],
    maps: dict[str, list[list[int] | None]],
    cfg: MFConfig,
    dataset_hash: str,
    say: Callable[[str], None],
) -> MultiFidelityModel:
    t0 = time.perf_counter()
    n = len(ok)
    space = InputSpace.from_dataset(hi, ok)
    inputs = dataset_inputs(hi, ok)
    x, _ = space.encode(inputs)
    y = {k: hi.outputs[k][ok] for k in names}
    units = {k: hi.output_attrs[k].get("unit", "") for k in names}
    k_folds = n if n <= cfg.loo_max else cfg.folds
    folds = np.array_split(np.random.default_rng(cfg.seed).permutation(n), k_folds)
    min_train = n - max(len(f) for f in folds)
    routes = [r for r in cfg.routes if r == "ridge"]
    if "net" in cfg.routes and cfg.network is not None and min_train >= MIN_NET_SAMPLES:
        routes.append("net")
    if not routes:
        raise MultiFidelityError(
            f"the network route needs {MIN_NET_SAMPLES} training samples per fold, the "
            f"{k_folds} folds leave {min_train}; add the ridge route or samples"
        )
    # cross-validated predictions by "candidate:route" (and "lo_only")
    cv: dict[str, dict[str, np.ndarray]] = {k: {} for k in names}

    def record(k: str, key: str, te: np.ndarray, pred: np.ndarray) -> None:
        cv[k].setdefault(key, np.full_like(y[k], np.nan))[te] = pred

    def fit_routes(k: str, cand: str, tr: np.ndarray, te: np.ndarray) -> None:
        """Fit ``cand`` (hi_only or correction) by every route on ``tr``, predict ``te``."""
        shape = y[k].shape[1:]
        if cand == "hi_only":
            target, base = y[k][tr], 0.0
        else:
            mask, rho, target = residual(y[k][tr], f_true[k][tr])
            base = place(rho * lo_at(f_cv[k][te], mask), mask, shape)
        for route in routes:
            if route == "ridge":
                mask, rg = fit_ridge(x[tr], target, max_modes=cfg.max_modes, energy=cfg.energy)
                delta = place(rg.predict(x[te]), mask, shape)
            else:
                head = fit_net(
                    x[tr],
                    target,
                    k,
                    units[k],
                    cfg.network,
                    cfg.cv_members,
                    residual=cand == "correction",
                )
                delta = net_mean(head, x[te])
            record(k, f"{cand}:{route}", te, base + delta)

    def best_route(k: str, cand: str) -> str:
        return min(
            routes, key=lambda r: float(np.median(sample_errors(cv[k][f"{cand}:{r}"], y[k])))
        )

    # stage 1: outputs that feed the low fidelity, so that held-out samples see predictions
    for te in folds:
        tr = np.setdiff1d(np.arange(n), te)
        for k in feeding:
            fit_routes(k, "hi_only", tr, te)
    feed_route = {k: best_route(k, "hi_only") for k in feeding}
    lo_true, lo_in = low.evaluate(_lo_inputs(links, inputs, y, n))
    if feeding:
        feed_cv = {k: cv[k][f"hi_only:{feed_route[k]}"] for k in feeding}
        lo_cv, _ = low.evaluate(_lo_inputs(links, inputs, feed_cv, n))
    else:
        lo_cv = lo_true
    n_out_lo = int((~np.asarray(lo_in, dtype=bool)).sum())
    if n_out_lo:
        warnings.warn(
            f"{n_out_lo} of {n} high-fidelity samples lie outside the low-fidelity model's "
            f"domain: its values there are extrapolations",
            OutOfDomainWarning,
            stacklevel=3,
        )
    f_true = {k: apply_maps(lo_true[k], m) for k, m in maps.items()}
    f_cv = {k: apply_maps(lo_cv[k], m) for k, m in maps.items()}
    for k, f in f_true.items():
        if f.shape != y[k].shape:
            raise MultiFidelityError(
                f"output {k}: the low-fidelity model returned shape {f.shape[1:]}, "
                f"declared {low.output_shapes[k]}; mapped it does not fit {y[k].shape[1:]}"
            )

    # stage 2: every candidate and route of the other outputs, fold by fold
    corrected = [k for k in names if k not in feeding]
    for i, te in enumerate(folds):
        tr = np.setdiff1d(np.arange(n), te)
        for k in corrected:
            fit_routes(k, "hi_only", tr, te)
            fit_routes(k, "correction", tr, te)
        say(f"cross-validation fold {i + 1}/{k_folds} ({len(te)} held out)")
    for k in corrected:
        cv[k]["lo_only"] = f_cv[k]

    alternatives: dict[str, dict[str, _OutputModel]] = {}
    net_heads: dict[str, _Head] = {}
    scores: dict[str, dict[str, object]] = {}
    for k in names:
        shape = y[k].shape[1:]
        errs = {c: sample_errors(p, y[k]) for c, p in cv[k].items()}
        cands_here = ("hi_only",) if k in feeding else CANDIDATES
        route = {c: best_route(k, c) for c in cands_here if c != "lo_only"}
        key = {c: "lo_only" if c == "lo_only" else f"{c}:{route[c]}" for c in cands_here}
        med = {c: float(np.median(errs[key[c]])) for c in cands_here}
        p95 = {c: float(np.quantile(errs[key[c]], 0.95)) for c in cands_here}
        if k in feeding:
            chosen, pays = "hi_only", False
            note = "feeds the low-fidelity input, so it is predicted hi_only"
        else:
            single = min(("lo_only", "hi_only"), key=med.__getitem__)
            need = (1.0 - cfg.margin) * med[single]
            pays = med["correction"] < need
            chosen = "correction" if pays else single
            verdict = "pays" if pays else "does not pay"
            note = (
                f"the correction {verdict}: {med['correction']:.3g} against {single} "
                f"{med[single]:.3g} (needs below {need:.3g})"
            )
        cands = {}
        for c in cands_here:
            head = _OutputModel(
                k, shape, units[k], c, route.get(c, ""), finite_mask(y[k]), maps.get(k)
            )
            target = y[k]
            if c == "correction":
                head.mask, head.rho, target = residual(y[k], f_true[k])
            if head.route == "net":
                tag = k if c == "hi_only" else f"{k}@{c}"
                members = cfg.network.members
                net_heads[tag] = fit_net(
                    x, target, k, units[k], cfg.network, members, residual=c == "correction"
                )
            elif head.route == "ridge":
                head.mask, head.ridge = fit_ridge(
                    x, target, max_modes=cfg.max_modes, energy=cfg.energy
                )
            head.q, head.scale = conformal_scale(cv[k][key[c]], y[k], head.mask, cfg.alpha)
            cands[c] = head
        alternatives[k] = cands
        scores[k] = {
            "cv_median_rel_l2": med,
            "cv_p95_rel_l2": p95,
            "routes": {c: {r: float(np.median(errs[f"{c}:{r}"])) for r in routes} for c in route},
            "route": route,
            "chosen": chosen,
            "pays": bool(pays),
            "rho": cands["correction"].rho if "correction" in cands else None,
            "conformal_q": cands[chosen].q,
            "note": note,
        }
        say(
            f"{k}: chosen {chosen}; CV median rel. L2 "
            + ", ".join(f"{c} {v:.3g}" for c, v in med.items())
            + f"; {note}"
        )
    hi_net = None
    if net_heads:
        hi_net = Surrogate(space, net_heads, {"config": asdict(cfg.network)})
    from rom.provenance import provenance

    meta = {
        "scores": scores,
        "training": {
            "n_high": n,
            "rows": ok.tolist(),
            "folds": k_folds,
            "routes": routes,
            "low_out_of_domain": n_out_lo,
            "dataset_hash": dataset_hash,
            "spec_hash": hi.attrs.get("spec_hash"),
            "spec_name": hi.attrs.get("spec_name"),
            "solver": hi.attrs.get("solver"),
            "wall_s": time.perf_counter() - t0,
        },
        "provenance": provenance(high_dataset=dataset_hash, low=low.identity()),
    }
    chosen_of = {k: str(scores[k]["chosen"]) for k in names}
    return MultiFidelityModel(low, space, links, chosen_of, alternatives, hi_net, cfg, meta)


def score_table(model: MultiFidelityModel) -> str:
    """Text table of the cross-validated errors of every candidate, per output."""
    from rom.reporting.tables import table

    rows = []
    for k, sc in model.meta["scores"].items():  # type: ignore[union-attr]
        med = sc["cv_median_rel_l2"]
        p95 = sc["cv_p95_rel_l2"]
        cells = [f"{med[c]:.3g} / {p95[c]:.3g}" if c in med else "-" for c in CANDIDATES]
        rows.append((k, *cells, sc["chosen"], "yes" if sc["pays"] else "no"))
    head = ("output", *(f"{c} med/p95" for c in CANDIDATES), "chosen", "pays")
    return table(head, rows)

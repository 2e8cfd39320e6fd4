"""Neural surrogates of dataset outputs: deep ensembles with conformal intervals.

A :class:`Surrogate` maps a sample's numeric and categorical inputs to every output of a dataset
(:mod:`rom.sweeps.store`): descent profiles (arrays on fixed grids) and scalars (discharge, pressure
drop, residence-time statistics). Per output it holds an ensemble of small multilayer
perceptrons (deep ensemble: Lakshminarayanan, Pritzel & Blundell, NeurIPS 2017,
arXiv:1612.01474) of one of two designs, chosen per output by K-fold cross-validation:

- ``pod``: proper orthogonal decomposition of the training outputs (SVD, modes up to 99.999 %
  of the variance, at most 16) and a network for the mode coefficients (the reduction x
  approximation split of EZyRB-style reduced-order models);
- ``direct``: a network for every output point, standardised per point.

Positive scalars are learnt in log space. Intervals are split-conformal (Vovk et al.,
Algorithmic Learning in a Random World, 2005; Lei et al., JASA 113 (2018) 1094) on a calibration
split held out from the ensemble's training: the score is ``|y - mean| / spread`` and the
interval ``mean +- q spread`` with q the finite-sample corrected (1 - alpha) quantile.

An input-domain guard flags predictions outside the training box (or with an unseen category)
and warns; it never silently extrapolates. Saving writes a folder: ``model.json`` (inputs,
bounds, units, designs, normalisations, calibration, scores, the training data hash) and
``weights.pt`` (tensors only, loaded with ``torch.load(weights_only=True)``).
"""

from __future__ import annotations

import json
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from rom.errors import SurrogateError
from rom.surrogate.conformal import conformal_quantile
from rom.sweeps.store import OK, Dataset

MODEL_FORMAT = "shaftrom.surrogate"
MODEL_VERSION = 1
DESIGNS = ("pod", "direct")


class OutOfDomainWarning(UserWarning):
    """A prediction was asked outside the training domain."""


@dataclass(frozen=True)
class TrainConfig:
    """Training settings (numerics of the surrogate, stored with the model).

    Attributes
    ----------
    members : int
        Ensemble size (>= 5 for the uncertainty estimate).
    width, depth : int
        Hidden layer width and number of hidden layers.
    max_epochs : int
        Full-batch Adam warm-up epochs.
    lbfgs_steps, patience : int
        L-BFGS steps (20 iterations each) and the early-stopping patience in steps on the
        member's validation split.
    lr, weight_decay : float
        Adam learning rate and L2 weight decay.
    val_fraction, cal_fraction : float
        Share of the fit samples each member holds out for early stopping, and share of all
        samples held out for the conformal calibration.
    cv_folds : int
        Folds of the design comparison.
    alpha : float
        Miscoverage of the intervals (0.1: 90 % intervals).
    seed : int
        Seed of every random choice.
    """

    members: int = 5
    width: int = 64
    depth: int = 3
    max_epochs: int = 300
    lbfgs_steps: int = 100
    patience: int = 10
    lr: float = 3e-3
    weight_decay: float = 0.0
    val_fraction: float = 0.15
    cal_fraction: float = 0.2
    cv_folds: int = 3
    alpha: float = 0.1
    seed: int = 0

    def __post_init__(self) -> None:
        if self.members < 2:
            raise SurrogateError(f"members = {self.members}: an ensemble needs at least 2")
        if not 0.0 < self.alpha < 1.0:
            raise SurrogateError(f"alpha = {self.alpha} must lie in (0, 1)")
        if not 0.0 < self.cal_fraction < 0.5 or not 0.0 < self.val_fraction < 0.5:
            raise SurrogateError("cal_fraction and val_fraction must lie in (0, 0.5)")


# --------------------------------------------------------------------------------------------
# Inputs
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class InputSpace:
    """Encoding of dataset inputs into network features, and the training domain."""

    numeric: tuple[str, ...]
    low: tuple[float, ...]
    high: tuple[float, ...]
    categorical: tuple[tuple[str, tuple[str, ...]], ...] = ()

    @classmethod
    def from_dataset(cls, ds: Dataset, rows: np.ndarray) -> InputSpace:
        num, lo, hi, cat = [], [], [], []
        for name in ds.input_order:
            v = ds.inputs[name][rows]
            if v.dtype == object:
                cat.append((name, tuple(sorted(set(v)))))
            else:
                num.append(name)
                lo.append(float(np.min(v)))
                hi.append(float(np.max(v)))
        return cls(tuple(num), tuple(lo), tuple(hi), tuple(cat))

    @property
    def names(self) -> tuple[str, ...]:
        """All input names (numeric first)."""
        return self.numeric + tuple(n for n, _ in self.categorical)

    def encode(self, inputs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Features (n, f) and the in-domain flag (n,) of a batch of inputs."""
        missing = [n for n in self.names if n not in inputs]
        if missing:
            raise SurrogateError(
                f"inputs missing: {', '.join(missing)}; needed: {', '.join(self.names)}"
            )
        n = len(np.atleast_1d(inputs[self.names[0]]))
        cols = []
        inside = np.ones(n, dtype=bool)
        for name, lo, hi in zip(self.numeric, self.low, self.high, strict=True):
            v = np.asarray(inputs[name], dtype=float).reshape(n)
            span = hi - lo if hi > lo else 1.0
            cols.append(2.0 * (v - lo) / span - 1.0)
            tol = 1e-9 * max(abs(lo), abs(hi), 1.0)
            inside &= (v >= lo - tol) & (v <= hi + tol)
        for name, levels in self.categorical:
            v = np.asarray(inputs[name], dtype=object).reshape(n)
            inside &= np.isin(v, levels)
            for level in levels:
                cols.append((v == level).astype(float))
        return np.column_stack(cols) if cols else np.zeros((n, 0)), inside

    def to_json(self) -> dict[str, object]:
        return {
            "numeric": list(self.numeric),
            "low": list(self.low),
            "high": list(self.high),
            "categorical": [[n, list(lv)] for n, lv in self.categorical],
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> InputSpace:
        return cls(
            tuple(d["numeric"]),
            tuple(d["low"]),
            tuple(d["high"]),
            tuple((n, tuple(lv)) for n, lv in d["categorical"]),
        )


# --------------------------------------------------------------------------------------------
# Output encodings
# --------------------------------------------------------------------------------------------


@dataclass
class OutputCodec:
    """Maps an output's values (n, *shape) to normalised network targets and back.

    ``mask`` selects the finite points (NaN in any training sample: dropped, predicted NaN);
    ``log`` is used for strictly positive scalars; ``pod`` holds the basis for that design.
    """

    name: str
    shape: tuple[int, ...]
    unit: str
    design: str
    mask: np.ndarray
    log: bool
    mean: np.ndarray
    scale: np.ndarray
    basis: np.ndarray | None = None  # (r, m) POD modes, for design "pod"
    coef_mean: np.ndarray | None = None
    coef_scale: np.ndarray | None = None

    @classmethod
    def fit(cls, name: str, y: np.ndarray, unit: str, design: str) -> OutputCodec:
        shape = y.shape[1:]
        flat = y.reshape(len(y), -1)
        mask = np.all(np.isfinite(flat), axis=0)
        if not mask.any():
            raise SurrogateError(f"output {name}: no point is finite in every training sample")
        z = flat[:, mask]
        log = bool(z.shape[1] == 1 and np.all(z > 0.0))
        if log:
            z = np.log(z)
        mean = z.mean(axis=0)
        if design == "pod" and z.shape[1] > 1:
            # one global scale: the modes then rank physical energy; per-point scaling would
            # blow up near-constant points (e.g. a stagnation point) into leading noisy modes
            scale = np.full(z.shape[1], float(np.std(z - mean)) or 1.0)
        else:
            scale = z.std(axis=0)
            scale = np.where(scale > 1e-12 * np.maximum(np.abs(mean), 1e-300), scale, 1.0)
        codec = cls(name, shape, unit, design, mask, log, mean, scale)
        if design == "pod" and z.shape[1] > 1:
            zc = (z - mean) / scale
            _, s, vt = np.linalg.svd(zc, full_matrices=False)
            energy = np.cumsum(s**2) / max(np.sum(s**2), 1e-300)
            r = int(min(16, np.searchsorted(energy, 1.0 - 1e-5) + 1, len(s)))
            codec.basis = vt[:r]
            c = zc @ codec.basis.T
            codec.coef_mean = c.mean(axis=0)
            # one scale for all modes (that of the leading one): the loss on the coefficients is
            # then the reconstruction error of the profile, not dominated by noisy minor modes
            codec.coef_scale = np.full(c.shape[1], float(c[:, 0].std()) or 1.0)
        elif design == "pod":
            codec.design = "direct"  # a scalar has nothing to reduce
        return codec

    @property
    def n_targets(self) -> int:
        return int(self.basis.shape[0]) if self.design == "pod" else int(self.mask.sum())  # type: ignore[union-attr]

    def encode(self, y: np.ndarray) -> np.ndarray:
        z = y.reshape(len(y), -1)[:, self.mask]
        if self.log:
            z = np.log(z)
        z = (z - self.mean) / self.scale
        if self.design == "pod":
            return (z @ self.basis.T - self.coef_mean) / self.coef_scale  # type: ignore[operator,union-attr]
        return z

    def decode_finite(self, t: np.ndarray) -> np.ndarray:
        """Network targets (n, k) -> values at the unmasked points only, (n, mask.sum())."""
        if self.design == "pod":
            z = (t * self.coef_scale + self.coef_mean) @ self.basis  # type: ignore[operator]
        else:
            z = t
        z = z * self.scale + self.mean
        return np.exp(z) if self.log else z

    def affine(self) -> tuple[np.ndarray, np.ndarray]:
        """``(W, b)`` with values = targets @ W + b at the unmasked points (linear codecs)."""
        if self.log:
            raise SurrogateError(f"output {self.name} is log-scaled: its decoding is not affine")
        if self.design == "pod":
            w = (self.coef_scale[:, None] * self.basis) * self.scale[None, :]  # type: ignore[index,operator]
            b = (self.coef_mean @ self.basis) * self.scale + self.mean  # type: ignore[operator]
            return w, b
        return np.diag(self.scale), self.mean

    def place(self, z: np.ndarray) -> np.ndarray:
        """Values at the unmasked points (n, mask.sum()) -> (n, *shape), NaN elsewhere."""
        out = np.full((len(z), self.mask.size), np.nan)
        out[:, self.mask] = z
        return out.reshape(len(z), *self.shape)

    def decode(self, t: np.ndarray) -> np.ndarray:
        """Network targets (n, k) -> values (n, *shape), NaN at masked points."""
        return self.place(self.decode_finite(t))

    def arrays(self) -> dict[str, torch.Tensor]:
        d = {"mask": self.mask, "mean": self.mean, "scale": self.scale}
        if self.basis is not None:
            d |= {"basis": self.basis, "coef_mean": self.coef_mean, "coef_scale": self.coef_scale}
        return {
            k: torch.as_tensor(np.asarray(v, dtype=float if k != "mask" else bool))
            for k, v in d.items()
        }

    def meta(self) -> dict[str, object]:
        return {
            "name": self.name,
            "shape": list(self.shape),
            "unit": self.unit,
            "design": self.design,
            "log": self.log,
        }

    @classmethod
    def restore(cls, meta: dict[str, Any], arrays: dict[str, torch.Tensor]) -> OutputCodec:
        a = {k: v.numpy() for k, v in arrays.items()}
        return cls(
            meta["name"],
            tuple(meta["shape"]),
            meta["unit"],
            meta["design"],
            a["mask"].astype(bool),
            bool(meta["log"]),
            a["mean"],
            a["scale"],
            a.get("basis"),
            a.get("coef_mean"),
            a.get("coef_scale"),
        )


# --------------------------------------------------------------------------------------------
# Networks
# --------------------------------------------------------------------------------------------


def _mlp(n_in: int, n_out: int, width: int, depth: int) -> torch.nn.Sequential:
    layers: list[torch.nn.Module] = []
    d = n_in
    for _ in range(depth):
        layers += [torch.nn.Linear(d, width), torch.nn.SiLU()]
        d = width
    layers.append(torch.nn.Linear(d, n_out))
    return torch.nn.Sequential(*layers)


def _fit_member(
    x: np.ndarray, t: np.ndarray, cfg: TrainConfig, seed: int
) -> tuple[torch.nn.Sequential, float, int]:
    """Train one network on (x, t) with its own validation split; return net, val loss, steps.

    Full-batch Adam for ``max_epochs`` (the warm-up), then L-BFGS with a strong-Wolfe line
    search, which converges far tighter on the small, smooth regression problems of solver
    sweeps; the state with the lowest validation loss is kept (early stopping after
    ``patience`` L-BFGS steps without improvement).
    """
    rng = np.random.default_rng(seed)
    n = len(x)
    perm = rng.permutation(n)
    n_val = max(1, int(round(cfg.val_fraction * n))) if n >= 8 else 0
    val, tr = perm[:n_val], perm[n_val:]
    torch.manual_seed(seed)
    net = _mlp(x.shape[1], t.shape[1], cfg.width, cfg.depth)
    xt, tt = _f32(x[tr]), _f32(t[tr])
    xv, tv = _f32(x[val]), _f32(t[val])
    best, best_state = math.inf, None

    def keep_if_best() -> bool:
        nonlocal best, best_state
        with torch.no_grad():
            vloss = (
                float(torch.mean((net(xv) - tv) ** 2))
                if n_val
                else float(torch.mean((net(xt) - tt) ** 2))
            )
        if vloss < best * (1.0 - 1e-6):
            best = vloss
            best_state = {k: v.detach().clone() for k, v in net.state_dict().items()}
            return True
        return False

    opt = torch.optim.Adam(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    for _ in range(cfg.max_epochs):
        opt.zero_grad()
        loss = torch.mean((net(xt) - tt) ** 2)
        loss.backward()
        opt.step()
    keep_if_best()
    lbfgs = torch.optim.LBFGS(
        net.parameters(), lr=1.0, max_iter=20, history_size=50, line_search_fn="strong_wolfe"
    )

    def closure() -> torch.Tensor:
        lbfgs.zero_grad()
        loss = torch.mean((net(xt) - tt) ** 2)
        loss.backward()
        return loss

    since, steps = 0, 0
    for steps in range(1, cfg.lbfgs_steps + 1):  # noqa: B007 - the count is returned
        lbfgs.step(closure)
        if keep_if_best():
            since = 0
        else:
            since += 1
            if since >= cfg.patience:
                break
    assert best_state is not None
    net.load_state_dict(best_state)
    net.eval()
    return net, best, cfg.max_epochs + steps


def _predict_nets(nets: list[torch.nn.Sequential], x: np.ndarray) -> np.ndarray:
    """Stack of member outputs (members, n, k), without gradients."""
    with torch.no_grad():
        xt = _f32(x)
        return np.stack([net(xt).numpy().astype(float) for net in nets])


def _f32(a: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(np.asarray(a, dtype=np.float32))


def rel_l2(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Relative L2 error per sample over the finite points of each sample's output."""
    p = pred.reshape(len(pred), -1)
    t = true.reshape(len(true), -1)
    ok = np.isfinite(p) & np.isfinite(t)
    num = np.sqrt(np.where(ok, (p - t) ** 2, 0.0).sum(axis=1))
    den = np.sqrt(np.where(ok, t**2, 0.0).sum(axis=1))
    return num / np.maximum(den, 1e-300)


# --------------------------------------------------------------------------------------------
# The surrogate
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Prediction:
    """Batched prediction: per output the ensemble mean, spread and conformal interval.

    ``in_domain[i]`` is False where sample ``i`` lies outside the training domain.
    """

    mean: dict[str, np.ndarray]
    std: dict[str, np.ndarray]
    lower: dict[str, np.ndarray]
    upper: dict[str, np.ndarray]
    in_domain: np.ndarray


@dataclass
class _Head:
    codec: OutputCodec
    nets: list[torch.nn.Sequential]
    q: float = 1.0  # conformal quantile of |y - mean| / spread


@dataclass
class Surrogate:
    """A trained surrogate (see the module docstring). Use :func:`train` or :meth:`load`."""

    space: InputSpace
    heads: dict[str, _Head]
    meta: dict[str, object] = field(default_factory=dict)

    @property
    def outputs(self) -> tuple[str, ...]:
        return tuple(self.heads)

    def predict(self, inputs: dict[str, np.ndarray], *, warn: bool = True) -> Prediction:
        """Predict every output for a batch of inputs (a mapping name -> array of n values).

        Pure: the model is not changed. Samples outside the training domain are flagged in
        ``Prediction.in_domain`` and reported with an :class:`OutOfDomainWarning`.
        """
        x, inside = self.space.encode(inputs)
        if warn and not inside.all():
            warnings.warn(
                f"{int((~inside).sum())} of {len(inside)} inputs lie outside the training domain "
                f"(see Prediction.in_domain); their predictions are extrapolations",
                OutOfDomainWarning,
                stacklevel=2,
            )
        mean, std, lo, hi = {}, {}, {}, {}
        for name, head in self.heads.items():
            m, s = self._member_values(head, x)
            mean[name], std[name] = m, s
            lo[name], hi[name] = m - head.q * s, m + head.q * s
        return Prediction(mean, std, lo, hi, inside)

    @staticmethod
    def _member_values(head: _Head, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ensemble mean and spread (ddof 1) of one output for encoded features ``x``.

        A linear decoding (POD or direct without log) is folded into one affine map applied
        to the network outputs in torch, so a batch of 1e5 profiles costs a few matrix
        products; log-scaled scalars are decoded member by member.
        """
        codec = head.codec
        with torch.no_grad():
            xt = _f32(x)
            outs = [net(xt) for net in head.nets]
            if codec.log:
                vals = [torch.as_tensor(codec.decode_finite(o.double().numpy())) for o in outs]
            else:
                w, b = codec.affine()
                wt = torch.as_tensor(w, dtype=torch.float32)
                bt = torch.as_tensor(b, dtype=torch.float32)
                vals = [torch.addmm(bt, o, wt) for o in outs]
            # two passes over contiguous member arrays (a reduction over a stacked leading
            # axis is an order of magnitude slower in torch on the CPU)
            mean_t = vals[0].clone()
            for v in vals[1:]:
                mean_t += v
            mean_t /= len(vals)
            var_t = torch.zeros_like(mean_t)
            for v in vals:
                var_t += (v - mean_t) ** 2
            var_t /= len(vals) - 1
            mean = mean_t.double().numpy()
            spread = var_t.sqrt().double().numpy()
        # floor the spread so that a unanimous ensemble still gets a finite-width interval
        floor = 1e-6 * float(np.max(np.abs(mean))) if mean.size else 1e-12
        return codec.place(mean), codec.place(np.maximum(spread, floor))

    # -- persistence ----------------------------------------------------------------------
    def save(self, folder: str | Path) -> Path:
        """Write ``model.json`` and ``weights.pt`` into ``folder``."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        tensors: dict[str, torch.Tensor] = {}
        heads_meta = {}
        for name, head in self.heads.items():
            for k, v in head.codec.arrays().items():
                tensors[f"{name}/codec/{k}"] = v
            for i, net in enumerate(head.nets):
                for k, v in net.state_dict().items():
                    tensors[f"{name}/member{i}/{k}"] = v
            heads_meta[name] = {
                **head.codec.meta(),
                "members": len(head.nets),
                "q": head.q,
                "n_targets": head.codec.n_targets,
            }
        torch.save(tensors, folder / "weights.pt")
        doc = {
            "format": MODEL_FORMAT,
            "version": MODEL_VERSION,
            "inputs": self.space.to_json(),
            "outputs": heads_meta,
            **self.meta,
        }
        (folder / "model.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
        return folder

    @classmethod
    def load(cls, folder: str | Path) -> Surrogate:
        """Load a saved surrogate (no dataset needed; weights loaded with weights_only=True).

        The folder is checked completely (:mod:`rom.surrogate.modelfile`); every tensor must
        have the shape its network or codec needs.

        Raises
        ------
        SurrogateError
            Naming the file and field that are missing, malformed or inconsistent.
        """
        from rom.surrogate.modelfile import read_model_folder

        folder = Path(folder)
        doc, tensors = read_model_folder(folder, MODEL_FORMAT, MODEL_VERSION)
        space = InputSpace.from_json(doc["inputs"])
        cfg = doc["config"]
        heads = {}
        n_in = len(space.numeric) + sum(len(levels) for _, levels in space.categorical)
        for name, hm in doc["outputs"].items():
            where = f"{folder / 'weights.pt'}: output {name}"
            arrays = {
                k.split("/")[-1]: v for k, v in tensors.items() if k.startswith(f"{name}/codec/")
            }
            missing = {"mask", "mean", "scale"} - set(arrays)
            if missing:
                raise SurrogateError(
                    f"{where}: codec tensor(s) {', '.join(sorted(missing))} missing"
                )
            codec = OutputCodec.restore(hm, arrays)
            n_mask = int(np.prod(codec.shape)) if codec.shape else 1
            k = int(codec.mask.sum())
            if codec.mask.size != n_mask or codec.mean.shape != (k,) or codec.scale.shape != (k,):
                raise SurrogateError(
                    f"{where}: codec shapes mask {codec.mask.shape}, mean {codec.mean.shape}, "
                    f"scale {codec.scale.shape} do not fit the output shape {codec.shape}"
                )
            if codec.design == "pod" and (
                codec.basis is None or codec.basis.shape != (hm["n_targets"], k)
            ):
                raise SurrogateError(f"{where}: POD basis missing or not ({hm['n_targets']}, {k})")
            nets = []
            for i in range(hm["members"]):
                net = _mlp(n_in, hm["n_targets"], cfg["width"], cfg["depth"])
                prefix = f"{name}/member{i}/"
                try:
                    net.load_state_dict(
                        {k[len(prefix) :]: v for k, v in tensors.items() if k.startswith(prefix)}
                    )
                except RuntimeError as exc:
                    first = str(exc).strip().splitlines()[0]
                    raise SurrogateError(
                        f"{where}: member {i} does not fit the network in model.json ({first})"
                    ) from exc
                net.eval()
                nets.append(net)
            heads[name] = _Head(codec, nets, float(hm["q"]))
        meta = {k: v for k, v in doc.items() if k not in ("format", "version", "inputs", "outputs")}
        return cls(space, heads, meta)


def member_outputs(model: Surrogate, x: np.ndarray) -> dict[str, np.ndarray]:
    """Every member's decoded output for encoded features ``x``: name -> (members, n, ...)."""
    return {
        name: np.stack([head.codec.decode(t) for t in _predict_nets(head.nets, x)])
        for name, head in model.heads.items()
    }


def dataset_inputs(ds: Dataset, rows: np.ndarray) -> dict[str, np.ndarray]:
    """The inputs of dataset rows as a mapping name -> array."""
    return {name: ds.inputs[name][rows] for name in ds.input_order}


def _split(n: int, frac: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    perm = rng.permutation(n)
    k = max(2, int(round(frac * n)))
    return np.sort(perm[k:]), np.sort(perm[:k])


def _cv_error(
    x: np.ndarray, y: np.ndarray, name: str, unit: str, design: str, cfg: TrainConfig
) -> float:
    """K-fold CV median relative L2 error of one design (single networks, for speed)."""
    rng = np.random.default_rng(cfg.seed + 17)
    folds = np.array_split(rng.permutation(len(x)), cfg.cv_folds)
    errs = []
    for k, test in enumerate(folds):
        train_idx = np.setdiff1d(np.arange(len(x)), test)
        codec = OutputCodec.fit(name, y[train_idx], unit, design)
        net, _, _ = _fit_member(x[train_idx], codec.encode(y[train_idx]), cfg, cfg.seed + 100 * k)
        pred = codec.decode(_predict_nets([net], x[test])[0])
        errs.append(rel_l2(pred, y[test]))
    return float(np.median(np.concatenate(errs)))


def train(
    ds: Dataset,
    *,
    outputs: tuple[str, ...] | None = None,
    config: TrainConfig | None = None,
    design: str = "auto",
    rows: np.ndarray | None = None,
    dataset_hash: str = "",
    progress: Callable[[str], None] | None = None,
) -> Surrogate:
    """Train a surrogate on the ok samples of ``ds`` (or the given ``rows``).

    Parameters
    ----------
    ds : Dataset
        Training data (:func:`rom.sweeps.store.load_dataset`).
    outputs : tuple of str, optional
        Outputs to learn (default: all).
    config : TrainConfig, optional
        Training settings.
    design : {"auto", "pod", "direct"}
        ``auto`` compares both designs per array output by K-fold CV and keeps the better.
    rows : array of int, optional
        Restrict training to these sample indices (e.g. for a learning curve).
    dataset_hash : str
        Hash of the training file, stored for provenance.
    progress : callable, optional
        Receives one line per finished stage.
    """
    cfg = config or TrainConfig()
    if design not in ("auto", *DESIGNS):
        raise SurrogateError(f"design = {design!r} is not one of auto, {', '.join(DESIGNS)}")
    say = progress or (lambda s: None)
    ok_rows = np.flatnonzero(ds.status == OK)
    if rows is not None:
        ok_rows = np.intersect1d(ok_rows, np.asarray(rows))
    names = outputs or tuple(ds.outputs)
    unknown = set(names) - set(ds.outputs)
    if unknown:
        raise SurrogateError(
            f"outputs {', '.join(sorted(unknown))} not in the dataset ({', '.join(ds.outputs)})"
        )
    if len(ok_rows) < 10:
        raise SurrogateError(
            f"{len(ok_rows)} ok samples: at least 10 are needed to train and calibrate"
        )
    rng = np.random.default_rng(cfg.seed)
    fit_rows, cal_rows = _split(len(ok_rows), cfg.cal_fraction, rng)
    fit_rows, cal_rows = ok_rows[fit_rows], ok_rows[cal_rows]
    space = InputSpace.from_dataset(ds, fit_rows)
    x_fit, _ = space.encode(dataset_inputs(ds, fit_rows))
    x_cal, _ = space.encode(dataset_inputs(ds, cal_rows))
    # tiny dense layers: one thread is fastest and leaves the other core to the next job
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _train(
            ds, names, cfg, design, fit_rows, cal_rows, space, x_fit, x_cal, dataset_hash, say
        )
    finally:
        torch.set_num_threads(threads)


def _train(
    ds: Dataset,
    names: tuple[str, ...],
    cfg: TrainConfig,
    design: str,
    fit_rows: np.ndarray,
    cal_rows: np.ndarray,
    space: InputSpace,
    x_fit: np.ndarray,
    x_cal: np.ndarray,
    dataset_hash: str,
    say: Callable[[str], None],
) -> Surrogate:
    heads: dict[str, _Head] = {}
    scores: dict[str, dict[str, object]] = {}
    t0 = time.perf_counter()
    for name in names:
        y = ds.outputs[name]
        unit = ds.output_attrs[name].get("unit", "")
        is_array = y.ndim > 1 and int(np.prod(y.shape[1:])) > 1
        cv: dict[str, float] = {}
        if design == "auto" and is_array:
            for d in DESIGNS:
                cv[d] = _cv_error(x_fit, y[fit_rows], name, unit, d, cfg)
            chosen = min(cv, key=cv.__getitem__)
        else:
            chosen = design if design != "auto" else "direct"
        codec = OutputCodec.fit(name, y[fit_rows], unit, chosen)
        t_fit = codec.encode(y[fit_rows])
        nets, epochs = [], []
        for m in range(cfg.members):
            net, _, ep = _fit_member(x_fit, t_fit, cfg, cfg.seed * 1000 + 7 * m + 1)
            nets.append(net)
            epochs.append(ep)
        head = _Head(codec, nets)
        mean, spread = Surrogate._member_values(head, x_cal)
        y_cal = y[cal_rows]
        score = np.abs(y_cal - mean) / spread
        finite = score[np.isfinite(score)]
        head.q = conformal_quantile(finite, cfg.alpha)
        heads[name] = head
        err_cal = rel_l2(mean, y_cal)
        scores[name] = {
            "design": codec.design,
            "cv_median_rel_l2": cv,
            "cal_median_rel_l2": float(np.median(err_cal)),
            "cal_p95_rel_l2": float(np.quantile(err_cal, 0.95)),
            "conformal_q": head.q,
            "epochs": epochs,
        }
        say(
            f"{name}: design {codec.design}"
            + (f" (CV {cv})" if cv else "")
            + f", calibration median rel. L2 {scores[name]['cal_median_rel_l2']:.2e}"
        )
    meta = {
        "config": cfg.__dict__,
        "training": {
            "dataset_hash": dataset_hash,
            "spec_hash": ds.attrs.get("spec_hash"),
            "spec_name": ds.attrs.get("spec_name"),
            "solver": ds.attrs.get("solver"),
            "spec_toml": ds.attrs.get("spec_toml"),
            "base_case_toml": ds.attrs.get("base_case_toml"),
            "numerics_json": ds.attrs.get("numerics_json"),
            "n_fit": int(len(fit_rows)),
            "n_calibration": int(len(cal_rows)),
            "fit_rows": fit_rows.tolist(),
            "calibration_rows": cal_rows.tolist(),
            "wall_s": time.perf_counter() - t0,
            "torch": torch.__version__,
        },
        "scores": scores,
    }
    return Surrogate(space, heads, meta)

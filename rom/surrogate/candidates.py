"""The candidates of one output: fits and scores shared by the cross-validation and the final model.

Low-fidelity values at the high-fidelity points, the correction's slope and residual, the ridge
and network fits, per-sample errors and the conformal quantile with its per-point scale.
"""

from __future__ import annotations

import numpy as np
import torch

from rom.surrogate.conformal import conformal_quantile
from rom.surrogate.ensemble import OutputCodec, Surrogate, TrainConfig, _fit_member, _Head, rel_l2
from rom.surrogate.ridge import RidgePOD


def finite_mask(y: np.ndarray) -> np.ndarray:
    return np.all(np.isfinite(y.reshape(len(y), -1)), axis=0)


def place(z: np.ndarray, mask: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    out = np.full((len(z), mask.size), np.nan)
    out[:, mask] = z
    return out.reshape(len(z), *shape)


def lo_at(f: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Low-fidelity values at the high-fidelity points ``mask``; 0 where it has none there
    (the correction is then all ``delta``)."""
    v = f.reshape(len(f), -1)[:, mask]
    return np.where(np.isfinite(v), v, 0.0)


def fit_ridge(
    x: np.ndarray, y: np.ndarray, *, max_modes: int, energy: float
) -> tuple[np.ndarray, RidgePOD]:
    """Finite-point mask of ``y`` and the ridge POD model of the finite points."""
    mask = finite_mask(y)
    return mask, RidgePOD.fit(x, y.reshape(len(y), -1)[:, mask], max_modes=max_modes, energy=energy)


def residual(y: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Mask, ``rho`` (least squares over the centred samples) and the residual
    ``y - rho f_L`` (n, *shape; NaN off the mask) that ``delta`` is fitted to."""
    mask = finite_mask(y)
    yh = y.reshape(len(y), -1)[:, mask]
    fl = lo_at(f, mask)
    fc = fl - fl.mean(axis=0)
    den = float(np.sum(fc**2))
    # a low-fidelity output that does not vary over the samples carries no slope information
    rho = float(np.sum((yh - yh.mean(axis=0)) * fc) / den) if den > 1e-300 else 1.0
    return mask, rho, place(yh - rho * fl, mask, y.shape[1:])


def fit_net(
    x: np.ndarray,
    y: np.ndarray,
    name: str,
    unit: str,
    net_cfg: TrainConfig,
    members: int,
    *,
    residual: bool = False,
) -> _Head:
    """An ensemble of ``members`` networks of the surrogate machinery for one output.

    POD design for arrays, direct for scalars; a residual (``delta`` of the correction) is never
    log-scaled, since its sign is not fixed.
    """
    if residual and y.ndim == 1:
        z = y.reshape(len(y), 1)
        sd = z.std(axis=0)
        sd = np.where(sd > 1e-300, sd, 1.0)
        codec = OutputCodec(
            name, (), unit, "direct", np.ones(1, dtype=bool), False, z.mean(axis=0), sd
        )
    else:
        codec = OutputCodec.fit(name, y, unit, "pod" if y.ndim > 1 else "direct")
    t = codec.encode(y)
    nets = [_fit_member(x, t, net_cfg, net_cfg.seed * 1000 + 7 * m + 1)[0] for m in range(members)]
    return _Head(codec, nets)


def net_mean(head: _Head, x: np.ndarray) -> np.ndarray:
    """Ensemble mean of a head (n, *shape), NaN off its mask."""
    if len(head.nets) > 1:
        return Surrogate._member_values(head, x)[0]
    return single_net(head, x)


def single_net(head: _Head, x: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        t = head.nets[0](torch.as_tensor(np.asarray(x, dtype=np.float32))).double().numpy()
    return head.codec.decode(t)


def sample_errors(pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Relative L2 error per sample; a missing prediction where the truth exists counts as 0."""
    p = np.where(np.isfinite(true) & ~np.isfinite(pred), 0.0, pred)
    return rel_l2(p, true)


def conformal_scale(
    pred: np.ndarray, true: np.ndarray, mask: np.ndarray, alpha: float
) -> tuple[float, np.ndarray]:
    """Quantile ``q`` and per-point scale (mask.sum(),) of the CV residuals of one output."""
    t = true.reshape(len(true), -1)[:, mask]
    p = pred.reshape(len(pred), -1)[:, mask]
    r = np.abs(t - np.where(np.isfinite(p), p, 0.0))
    floor = 1e-9 * max(float(np.max(np.abs(t))), 1e-300)
    scale = np.maximum(np.sqrt(np.mean(r**2, axis=0)), floor)
    return conformal_quantile((r / scale).ravel(), alpha), scale

"""Anderson mixing for fixed-point iterations (the accelerator of the viscoplastic Picard solver).

Anderson 1965, J. ACM 12:547, doi:10.1145/321296.321305; for Picard iterations of flow problems
see Pollock, Rebholz & Xiao 2019, SIAM J. Numer. Anal. 57:615, doi:10.1137/18M1206151.
"""

from __future__ import annotations

import numpy as np


def anderson_update(
    y: np.ndarray,
    g: np.ndarray,
    ys: list[np.ndarray],
    fs: list[np.ndarray],
    depth: int,
    damping: float,
) -> np.ndarray:
    """One step of Anderson mixing for the fixed point ``y = g(y)`` (type II, damped).

    ``ys`` and ``fs`` hold the previous iterates and residuals ``g - y`` and are updated in
    place. With ``depth = 0`` this is relaxed Picard ``y + damping (g - y)``.
    """
    f = g - y
    ys.append(y.copy())
    fs.append(f.copy())
    if len(ys) > depth + 1:
        ys.pop(0)
        fs.pop(0)
    step = y + damping * f
    if depth == 0 or len(fs) < 2:
        return step
    d_f = np.array([fs[i + 1] - fs[i] for i in range(len(fs) - 1)]).T
    d_y = np.array([ys[i + 1] - ys[i] for i in range(len(ys) - 1)]).T
    gamma = np.linalg.lstsq(d_f, f, rcond=None)[0]
    out = step - (d_y + damping * d_f) @ gamma
    if not np.all(np.isfinite(out)):
        ys.clear()
        fs.clear()
        return step
    return out

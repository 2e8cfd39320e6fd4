"""Split-conformal intervals: the finite-sample corrected quantile of nonconformity scores.

With ``n`` calibration scores, the ``ceil((n + 1)(1 - alpha)) / n`` empirical quantile (the
next larger score, never interpolated) bounds a new score with probability at least
``1 - alpha`` (Vovk, Gammerman & Shafer, Algorithmic Learning in a Random World, Springer 2005;
Lei et al., J. Am. Stat. Assoc. 113 (2018) 1094, doi:10.1080/01621459.2017.1307116).
"""

from __future__ import annotations

import math

import numpy as np


def conformal_quantile(scores: np.ndarray, alpha: float) -> float:
    """Finite-sample corrected ``(1 - alpha)`` quantile of the scores.

    Parameters
    ----------
    scores : ndarray, shape (n,)
        Nonconformity scores of the calibration points (finite).
    alpha : float
        Miscoverage, in (0, 1): 0.1 gives 90 % intervals.

    Returns
    -------
    float
        The score ``q`` with ``|y - mean| <= q * scale`` for at least ``1 - alpha`` of new points.
    """
    n = scores.size
    level = min(1.0, math.ceil((n + 1) * (1.0 - alpha)) / n)
    return float(np.quantile(scores, level, method="higher"))

"""Errors raised by the ``fem_core`` solvers."""

from __future__ import annotations

import numpy as np


class ConvergenceError(RuntimeError):
    """A nonlinear iteration did not reach its tolerance.

    The solvers never return an unconverged field: they raise this error instead, carrying the
    residual history so that a caller can see whether the iteration stalled or diverged.

    Parameters
    ----------
    message : str
        What failed, with the tolerance and the iteration limit.
    history : array_like, shape (n_iterations,)
        The convergence measure of every iteration (dimensionless, relative).
    """

    def __init__(self, message: str, history: np.ndarray | list[float]) -> None:
        super().__init__(message)
        self.history = np.asarray(history, dtype=float)

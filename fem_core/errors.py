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


class FluidisationError(ValueError):
    """The upward gas drag reaches the weight of the bed: the solid model does not apply.

    Parameters
    ----------
    message : str
        Where and by how much the drag exceeds the weight.
    fraction : float
        Area fraction of the bed where it does (-).
    max_ratio : float
        Largest ratio of upward drag to bed weight (-).
    """

    def __init__(self, message: str, fraction: float, max_ratio: float) -> None:
        super().__init__(message)
        self.fraction = fraction
        self.max_ratio = max_ratio


class ProblemSizeError(ValueError):
    """A problem exceeds a cap on its size; the message says the cap and how to lift it."""

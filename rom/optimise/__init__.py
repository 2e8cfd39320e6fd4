"""Surrogate-backed process optimisation with optuna, every optimum verified by the full solver."""

from rom.optimise.study import (
    OBJECTIVES,
    Goal,
    OptimiseResult,
    Optimum,
    objective_values,
    optimise,
)

__all__ = [
    "Goal",
    "OBJECTIVES",
    "OptimiseResult",
    "Optimum",
    "objective_values",
    "optimise",
]

"""The measured-data loop: baseline, residual structure, effects, refit, held-out check.

``run_measured(data)`` runs the loop for every quantity with rows in a measured-data folder:

- :mod:`rom.loop.base`: the data types (observations, parameters, terms, model protocol);
- :mod:`rom.loop.models`: observations and baseline models per quantity (Ergun for the tube
  pressure drop, Beverloo for the tube discharge);
- :mod:`rom.loop.profiles`: the kinematic (Nedderman-Tuzun) baseline of descent profiles;
- :mod:`rom.loop.effects`: the effects library (model extensions with a rationale, a reference
  and a category);
- :mod:`rom.loop.engine`: fits, held-out checks, residual structure, trace scores, acceptance;
- :mod:`rom.loop.select`: calibration before physics, greedy selection of effects, the outer
  cross-validation that judges the selection;
- :mod:`rom.loop.verdict`: what the final model leaves (``unexplained``, discrepancy check);
- :mod:`rom.loop.report`: markdown, JSON and residual plots.

Measured-like folders with hidden effects for testing the loop are written by
``benchmarks/loop_synthetic.py``, outside the package, with functional forms of their own.
"""

from __future__ import annotations

from collections.abc import Sequence

from rom.loop.base import LoopError
from rom.loop.effects import CATEGORIES, NON_PHYSICAL, Effect, effects_for, library
from rom.loop.engine import LoopSettings
from rom.loop.models import QUANTITIES, available_quantities, baseline_model, observations
from rom.loop.select import LoopResult, run_loop
from rom.measured.schema import MeasuredData


def run_measured(
    data: MeasuredData,
    quantities: Sequence[str] | None = None,
    settings: LoopSettings | None = None,
) -> dict[str, LoopResult]:
    """Run the loop on each quantity of ``data`` (default: every quantity with rows).

    Raises
    ------
    LoopError
        A requested quantity is unknown or has no usable rows.
    """
    wanted = tuple(quantities) if quantities else available_quantities(data)
    if not wanted:
        raise LoopError(f"{data.folder}: no rows for any loop quantity ({', '.join(QUANTITIES)})")
    out = {}
    for q in wanted:
        obs = observations(data, q)
        out[q] = run_loop(obs, baseline_model(q), effects_for(q), settings)
    return out


__all__ = [
    "CATEGORIES",
    "Effect",
    "LoopError",
    "LoopResult",
    "LoopSettings",
    "NON_PHYSICAL",
    "QUANTITIES",
    "effects_for",
    "library",
    "run_loop",
    "run_measured",
]

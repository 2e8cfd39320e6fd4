# %% [markdown]
# # Optimisation with optuna, verified by the FEM
# Uses the surrogate of notebook 03 (trained there) to find the slide opening and gas flow
# with the most uniform descent at level 1 under a pressure-drop limit; the optimum is solved
# by the FEM and compared with the surrogate's interval.

# %%
import os
from pathlib import Path

from rom.optimise import Goal, optimise

OUT = Path(os.environ.get("SHAFTROM_NOTEBOOK_OUT", "runs/notebooks"))
SMOKE = os.environ.get("SHAFTROM_SMOKE") == "1"
model_dir = OUT / "03_model"
assert model_dir.exists(), "run notebook 03 first"

# %%
goal = Goal(
    objectives=("uniformity",),
    level="level_1",
    dp_max_Pa=400.0,
    vary=("slide_opening_m", "gas_flow_m3_s"),
    fixed=(("discharge_rate_m3_s", 0.0032),),
)
res = optimise(model_dir, goal, OUT / "04_optimise", trials=10 if SMOKE else 100, rounds=1)
best = res.optima[0]
print(
    "optimum",
    best.params,
    "surrogate",
    best.surrogate,
    "interval",
    best.interval,
    "FEM",
    best.solver,
    "agrees",
    best.agrees,
)
assert best.solver is not None

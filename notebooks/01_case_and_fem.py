# %% [markdown]
# # The case and the FEM solve
# The BFI demonstrator as one case (geometry, DR pellets, operating point), its FEM solve
# (Bingham-Papanastasiou descent), the descent profiles on the four evaluation levels, and the
# gas pressure through the bed. Kept as a jupytext percent script; `SHAFTROM_SMOKE=1` (set by
# the tests) uses a coarse mesh. Figures go to `$SHAFTROM_NOTEBOOK_OUT` (default `runs/notebooks`).

# %%
import os
from dataclasses import replace
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from rom.case.defaults import demonstrator_case
from rom.engines.fem_run import run_fem
from rom.reporting.tables import case_summary

SMOKE = os.environ.get("SHAFTROM_SMOKE") == "1"
OUT = Path(os.environ.get("SHAFTROM_NOTEBOOK_OUT", "runs/notebooks"))
OUT.mkdir(parents=True, exist_ok=True)

# %%
case = demonstrator_case()
case = case.with_(operating=replace(case.operating, gas_flow_m3_s=1200 / 3600))  # 1200 m3/h
print(case_summary(case))

# %%
run = run_fem(case, mesh_size_m=0.12 if SMOKE else None)
print(
    f"continuity error {run.continuity_error:.2%}, RTD mean {run.rtd_mean_s / 60:.1f} min, "
    f"CV {run.rtd_cv:.2f}, stagnant fraction {run.stagnant_fraction:.1%}"
)
print("gas pressure at the levels [Pa]:", {k: round(v) for k, v in run.tap_pressure_Pa.items()})

# %%
fig, ax = plt.subplots(figsize=(7, 4))
for (name, z), v in zip(run.levels, run.profiles_m_s, strict=True):
    ax.plot(run.x_m, v * 1e3, label=f"{name} (z = {z:.2f} m)")
ax.axhline(
    case.operating.discharge_rate_m3_s / (1.2 * 0.3) * 1e3,
    color="k",
    ls=":",
    label="mean surface descent",
)
ax.set_xlabel("distance from the axis [m]")
ax.set_ylabel("descent velocity [mm/s]")
ax.legend(fontsize=8)
ax.grid(alpha=0.3)
fig.tight_layout()
fig.savefig(OUT / "01_profiles.png", dpi=100)
assert np.nanmax(run.profiles_m_s) > 0.0

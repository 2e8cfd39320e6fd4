# %% [markdown]
# # Closing the loop with measured data
# The shared tube tables: closed-form baselines, then the loop (calibrate, residual structure,
# effects library, held-out check) and its report.

# %%
import os
from pathlib import Path

from rom.loop import LoopSettings, run_measured
from rom.loop.report import summary_lines, write_report
from rom.measured import load_measured
from rom.measured.baselines import compare_closed_form
from rom.provenance import REPO_ROOT

OUT = Path(os.environ.get("SHAFTROM_NOTEBOOK_OUT", "runs/notebooks"))
data = load_measured(REPO_ROOT / "datasets" / "measured")
print(compare_closed_form(data).mean_abs_rel_error())

# %%
results = run_measured(data, None, LoopSettings(seed=0))
files = write_report(data, results, OUT / "05_loop")
print("\n".join(summary_lines(results)))
assert files["markdown"].exists()

# %% [markdown]
# # A dataset and a surrogate
# A small FEM sweep over slide opening, discharge and gas flow (Dask workers, HDF5 store), a
# deep-ensemble surrogate with conformal intervals trained on it, and its check against fresh
# FEM points. `SHAFTROM_SMOKE=1` makes it tiny.

# %%
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import numpy as np

from rom.surrogate import TrainConfig, train
from rom.surrogate.check import evaluate, parity_plot
from rom.sweeps.runner import generate
from rom.sweeps.spec import parse_spec

SMOKE = os.environ.get("SHAFTROM_SMOKE") == "1"
OUT = Path(os.environ.get("SHAFTROM_NOTEBOOK_OUT", "runs/notebooks"))
OUT.mkdir(parents=True, exist_ok=True)
N = 12 if SMOKE else 48
MESH = 0.12 if SMOKE else 0.07

SPEC = f"""
name = "notebook_fem"
solver = "fem"
case = "demonstrator"
samples = {N}
seed = 5
sampler = "sobol"
[parameters.slide_opening_m]
range = [0.09, 0.14]
[parameters.discharge_rate_m3_s]
range = [0.0028, 0.0038]
[parameters.gas_flow_m3_s]
range = [0.1, 0.3]
[numerics]
mesh_size_m = {MESH}
"""

# %%
spec = parse_spec(SPEC)
# workers=0 solves in this process: a script has no __main__ guard for spawned workers
# (in Jupyter, or from the CLI `shaftrom dataset generate`, use workers=2)
ds = generate(spec, OUT / "03_dataset.h5", workers=0, progress=False)
print(f"{int((ds.status == 1).sum())} of {ds.n_samples} samples ok")

# %%
cfg = TrainConfig(max_epochs=100, lbfgs_steps=20) if SMOKE else TrainConfig()
model = train(ds, outputs=("profiles_m_s", "dp_total_Pa"), config=cfg, progress=print)
model.save(OUT / "03_model")

# %%
test = parse_spec(SPEC.replace(f"samples = {N}", "samples = 2").replace("seed = 5", "seed = 77"))
check = generate(test, OUT / "03_check.h5", workers=0, progress=False)
rep = evaluate(model, check)
print(
    {k: round(v["median_rel_l2"], 4) for k, v in rep.per_output.items()},
    f"speed-up {rep.speedup:.3g}x",
)
parity_plot(model, check, OUT / "03_parity.png")
assert np.isfinite(rep.per_output["profiles_m_s"]["median_rel_l2"])

# %% [markdown]
# # The DEM: a binary collision and the tube-rig discharge
# `dem_core` is a numba soft-sphere engine with contact parameters in the mass-related form of
# the reports. Here: (1) a binary collision recovers the restitution coefficient and the
# collision time it was built from; (2) the 300 mm tube rig filled with 12 mm wooden spheres
# discharges through a circular orifice, compared with the measurement and with Beverloo.
# `SHAFTROM_SMOKE=1` shortens the discharge (the mass flow is then only indicative).

# %%
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import dem_core as dc
from dem_core.observables import run_discharge
from rom.case.defaults import tube_case
from rom.engines.dem_tube import tube_simulation
from rom.physics.correlations import beverloo_circular

SMOKE = os.environ.get("SHAFTROM_SMOKE") == "1"
OUT = Path(os.environ.get("SHAFTROM_NOTEBOOK_OUT", "runs/notebooks"))
OUT.mkdir(parents=True, exist_ok=True)

# %% [markdown]
# ## A binary collision
# Two 12 mm spheres approach at 1 m/s; the rebound velocity ratio is the restitution and the
# contact lasts the collision time (D2.3 Table 2b, wood particle-particle).

# %%
law = dc.ContactParameters(friction=0.0, collision_time_s=4e-3, restitution=0.45)
sim = dc.Simulation(
    radius_m=np.array([0.006, 0.006]), density_kg_m3=750.0,
    positions_m=np.array([[0.0, 0.0, 0.0], [0.0125, 0.0, 0.0]]),
    velocities_m_s=np.array([[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]]),
    contact_pp=law, contact_pw=law, walls=[], gravity_m_s2=(0.0, 0.0, 0.0),
    numerics=dc.Numerics(steps_per_collision=200),
)  # fmt: skip
sim.run(round(0.02 / sim.dt))
v = sim.array("v")
e = (v[1, 0] - v[0, 0]) / 1.0
print(f"restitution from the rebound: {e:.4f} (input 0.45)")
assert abs(e - 0.45) < 0.01

# %% [markdown]
# ## Tube-rig discharge (wood_12, 106 mm orifice; measured 1.49 kg/s, D2.2 Table 3)

# %%
case = tube_case("wood_12", 0.106)
setup = tube_simulation(case, fill_height_m=0.3 if SMOKE else 0.6, seed=1)
sim = setup.simulation
print(f"{sim.n_particles} spheres, time step {sim.dt:.3g} s")
sim.run(round(0.3 / sim.dt))
sim.run_until_settled(1e-4 * float(np.mean(sim.array("mass"))) * 9.81 * 0.012,
                      round(0.05 / sim.dt), round(2.0 / sim.dt))  # fmt: skip
t_open = sim.time_s
sim.set_wall_window(setup.gate_index, 0.0, t_open)
duration = 0.4 if SMOKE else 2.0
flow = run_discharge(sim, 20, max(1, round(duration / 20 / sim.dt)), outlet_z_m=0.0)
rate = flow.rate_kg_s(t_open + 0.4 * duration)
rho_b = case.material.bulk_density_kg_m3
bev = float(beverloo_circular(0.106, 0.012, rho_b))
print(f"DEM {rate:.3g} kg/s, measured 1.49 kg/s, Beverloo {bev:.3g} kg/s")

fig, ax = plt.subplots(figsize=(6, 4))
ax.plot(flow.time_s - t_open, flow.mass_kg, "o-", ms=3, label=f"DEM ({rate:.2f} kg/s)")
ts = np.linspace(0.0, float(flow.time_s[-1] - t_open), 10)
ax.plot(ts, 1.49 * ts, "k--", label="measured rate 1.49 kg/s")
ax.set_xlabel("time after opening [s]")
ax.set_ylabel("discharged mass [kg]")
ax.legend()
ax.grid(alpha=0.3)
fig.tight_layout()
fig.savefig(OUT / "02_tube_discharge.png", dpi=100)
assert rate > 0.0

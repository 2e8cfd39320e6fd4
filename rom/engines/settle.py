"""The settle protocol of a DEM bed before its gate opens: one description, run by dem_core.

A freshly inserted lattice first collapses for a fixed time, then runs in checks of a fixed
length until the mean kinetic energy per particle (translation plus rotation) falls below a
scale-free limit, or a longest settling time is reached. :class:`SettleProtocol` holds the
numbers in time steps; :func:`settle` runs it in dem_core and
:func:`rom.engines.lammps.deck.settle_lines` writes the same protocol as LAMMPS commands.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import dem_core as dc

#: Mean kinetic energy per particle below which a bed counts as settled, in units of the
#: potential energy of lifting the particle by its diameter (1e-4: scale-free criterion).
SETTLED_KE_FRACTION = 1e-4
#: Collapse time of the inserted lattice before the first check [s].
COLLAPSE_S = 0.3
#: Interval between two kinetic-energy checks [s].
CHECK_S = 0.05


@dataclass(frozen=True)
class SettleProtocol:
    """Settle before the gate opens, in time steps of the run.

    Run ``collapse_steps`` (the lattice collapses), then check every ``check_steps`` until the
    kinetic energy per particle is below ``kinetic_energy_per_particle_J`` [J], for at most
    ``max_steps`` after the collapse (:attr:`max_checks` checks).
    """

    kinetic_energy_per_particle_J: float
    collapse_steps: int
    check_steps: int
    max_steps: int

    @property
    def max_checks(self) -> int:
        """Most kinetic-energy checks (the last one may end after ``max_steps``)."""
        return math.ceil(self.max_steps / self.check_steps)

    @classmethod
    def for_bed(
        cls, mass_kg: np.ndarray, diameter_m: float, dt_s: float, *, max_s: float
    ) -> SettleProtocol:
        """The protocol of a bed of particle masses ``mass_kg`` [kg] and diameter ``diameter_m``.

        The limit is :data:`SETTLED_KE_FRACTION` of ``m g d`` with the mean mass; collapse
        :data:`COLLAPSE_S`, checks every :data:`CHECK_S`, at most ``max_s`` [s], all rounded
        to steps of ``dt_s`` [s].
        """
        ke = SETTLED_KE_FRACTION * float(np.mean(mass_kg)) * dc.DEFAULT_GRAVITY_M_S2 * diameter_m
        return cls(
            kinetic_energy_per_particle_J=ke,
            collapse_steps=round(COLLAPSE_S / dt_s),
            check_steps=max(1, round(CHECK_S / dt_s)),
            max_steps=round(max_s / dt_s),
        )


def settle(sim: dc.Simulation, protocol: SettleProtocol) -> bool:
    """Run ``protocol`` on ``sim``; whether the bed came to rest within it."""
    sim.run(protocol.collapse_steps)
    return sim.run_until_settled(
        protocol.kinetic_energy_per_particle_J, protocol.check_steps, protocol.max_steps
    )

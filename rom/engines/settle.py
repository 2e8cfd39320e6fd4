"""The settle and packing protocols of a DEM bed before its gate opens, run by dem_core.

A freshly inserted lattice first collapses for a fixed time, then runs in checks of a fixed
length until the mean kinetic energy per particle (translation plus rotation) falls below a
scale-free limit, or a longest settling time is reached. :class:`SettleProtocol` holds the
numbers in time steps; :func:`settle` runs it in dem_core and
:func:`rom.engines.lammps.deck.settle_lines` writes the same protocol as LAMMPS commands.

:class:`PackingProtocol` packs a bed to a measured bulk porosity as rigs are filled and
compacted (:func:`pack`): a bed that settles looser than the target at the measured friction
is compacted by lowering the friction in steps, each relaxed to rest, and the measured friction
is then restored; a bed that settles denser is refilled with its friction scaled up (a looser
fill, the fill scale bisected) and settled again at the measured friction. Only the packing is
taken from the measurement; the contact parameters of the flow stay the measured ones.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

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


class PackingError(ValueError):
    """A packing protocol cannot reach its target porosity, or is set up wrongly."""


@dataclass(frozen=True)
class PackingProtocol:
    """Pack a bed to ``target_porosity`` by scaling its friction during the fill.

    Parameters
    ----------
    target_porosity : float
        Bulk porosity to reach [-] (a measured one).
    tolerance : float
        Accepted distance from the target [-].
    fill_scales : tuple of float
        Friction scales (sliding and rolling, :meth:`dem_core.Simulation.set_friction_scale`)
        of the fill tried in turn, loosest last: a fill denser than the target (no lever
        lowers its porosity further) is redone with the next one.
    step_ratio : float
        Each compaction step multiplies the friction scale by this (0 < ratio < 1).
    min_scale : float
        Lowest friction scale tried [-]; below it the protocol gives up.
    relax_s : float
        Longest relaxation per compaction step [s] (it ends earlier at rest).
    max_bisections : int
        Most fills tried between a too dense and a too loose fill.
    strict : bool
        Raise :class:`PackingError` where the target cannot be reached; otherwise (default)
        warn and go on with the closest bed reached, its ``PackingResult.reached`` False.
    """

    target_porosity: float
    tolerance: float = 0.005
    fill_scales: tuple[float, ...] = (1.0, 2.0, 4.0)
    step_ratio: float = 0.8
    min_scale: float = 0.02
    relax_s: float = 0.15
    max_bisections: int = 4
    strict: bool = False

    def __post_init__(self) -> None:
        if not 0.0 < self.target_porosity < 1.0:
            raise PackingError(f"target_porosity must lie in (0, 1), got {self.target_porosity}")
        if not 0.0 < self.tolerance < 0.1:
            raise PackingError(f"tolerance must lie in (0, 0.1), got {self.tolerance}")
        if not 0.0 < self.step_ratio < 1.0:
            raise PackingError(f"step_ratio must lie in (0, 1), got {self.step_ratio}")
        if not self.fill_scales or any(not f > 0.0 for f in self.fill_scales):
            raise PackingError(f"fill_scales must be positive, got {self.fill_scales}")
        if self.max_bisections < 0:
            raise PackingError(f"max_bisections must be >= 0, got {self.max_bisections}")
        if not (0.0 < self.min_scale < min(self.fill_scales) and self.relax_s > 0.0):
            raise PackingError("min_scale must lie in (0, min(fill_scales)) and relax_s be > 0")


@dataclass(frozen=True)
class PackingResult:
    """What :func:`pack` did: the porosity reached, the fill and final friction scales, the
    porosity after each stage, and the simulated time [s]."""

    porosity: float
    target_porosity: float
    tolerance: float
    fill_scale: float
    compaction_scale: float
    history: tuple[tuple[float, float], ...] = field(default=())
    time_s: float = 0.0

    @property
    def reached(self) -> bool:
        """Whether the final porosity lies within twice the protocol's tolerance of the target
        (the last settle at the measured friction may move it a little)."""
        return abs(self.porosity - self.target_porosity) <= 2.0 * self.tolerance

    def as_dict(self) -> dict:
        """JSON-ready dictionary."""
        return {
            "porosity": self.porosity,
            "target_porosity": self.target_porosity,
            "tolerance": self.tolerance,
            "reached": self.reached,
            "fill_friction_scale": self.fill_scale,
            "compaction_friction_scale": self.compaction_scale,
            "stages": [{"friction_scale": f, "porosity": e} for f, e in self.history],
            "time_s": self.time_s,
        }


def pack(
    make_sim: Callable[[], dc.Simulation],
    settle_protocol: Callable[[dc.Simulation], SettleProtocol],
    porosity: Callable[[dc.Simulation], float],
    protocol: PackingProtocol,
) -> tuple[dc.Simulation, PackingResult]:
    """Fill, compact and restore a bed to the protocol's target porosity.

    ``make_sim()`` builds a fresh bed (lattice above a closed gate); ``settle_protocol(sim)``
    its settle protocol; ``porosity(sim)`` its bulk porosity, always taken at the measured
    friction. A fill settles with its friction scaled by ``f``, then settles again with the
    measured friction restored (raising friction again does not loosen a bed, lowering it
    compacts it). Fills are tried in the order of ``fill_scales``: a bed denser than the target
    is redone with the next, looser fill; between a too dense and a too loose fill the fill
    scale is bisected. A first fill looser than the target is compacted: the friction is
    lowered by ``step_ratio`` per stage, each stage relaxed to rest (at most ``relax_s``), until
    the porosity is at most ``target + tolerance``, and the measured friction restored.

    Raises
    ------
    PackingError
        With ``protocol.strict``, if even the loosest fill is denser than the target, or the
        lowest friction scale leaves it looser (otherwise a warning, and the closest bed).
    """
    target, tol = protocol.target_porosity, protocol.tolerance
    history: list[tuple[float, float]] = []

    def fill(f: float) -> tuple[dc.Simulation, float]:
        sim = make_sim()
        sim.set_friction_scale(f)
        settle(sim, settle_protocol(sim))
        if f != 1.0:
            sp = settle_protocol(sim)
            sim.set_friction_scale(1.0)
            sim.run_until_settled(sp.kinetic_energy_per_particle_J, sp.check_steps, sp.max_steps)
        eps = porosity(sim)
        history.append((f, eps))
        return sim, eps

    dense_f = None
    for f in protocol.fill_scales:
        sim, eps = fill(f)
        if abs(eps - target) <= tol:
            return sim, PackingResult(eps, target, tol, f, 1.0, tuple(history), sim.time_s)
        if eps > target:
            break
        dense_f = f
    else:
        msg = (
            f"the loosest fill (friction x {protocol.fill_scales[-1]:g}) packs at porosity "
            f"{eps:.4f}, below the target {target:.4f}: add a looser fill scale"
        )
        if protocol.strict:
            raise PackingError(msg)
        warnings.warn(f"packing target missed: {msg}", stacklevel=2)
        return sim, PackingResult(eps, target, tol, f, 1.0, tuple(history), sim.time_s)
    if dense_f is not None:
        # between a dense and a loose fill: bisect the fill scale
        lo, hi = dense_f, f
        for _ in range(protocol.max_bisections):
            mid = 0.5 * (lo + hi)
            sim, eps = fill(mid)
            if abs(eps - target) <= tol:
                break
            lo, hi = (mid, hi) if eps < target else (lo, mid)
        return sim, PackingResult(eps, target, tol, mid, 1.0, tuple(history), sim.time_s)
    sp = settle_protocol(sim)
    relax = max(1, round(protocol.relax_s / sim.dt))
    scale = f
    while eps > target + tol:
        scale *= protocol.step_ratio
        if scale < protocol.min_scale:
            msg = (
                f"friction x {scale / protocol.step_ratio:.3g} still packs at porosity "
                f"{eps:.4f}, above the target {target:.4f}: the friction lever is exhausted"
            )
            if protocol.strict:
                raise PackingError(msg)
            warnings.warn(f"packing target missed: {msg}", stacklevel=2)
            break
        sim.set_friction_scale(scale)
        sim.run_until_settled(sp.kinetic_energy_per_particle_J, sp.check_steps, relax)
        eps = porosity(sim)
        history.append((scale, eps))
    sim.set_friction_scale(1.0)
    sim.run_until_settled(sp.kinetic_energy_per_particle_J, sp.check_steps, sp.max_steps)
    eps = porosity(sim)
    history.append((1.0, eps))
    return sim, PackingResult(eps, target, tol, f, scale, tuple(history), sim.time_s)

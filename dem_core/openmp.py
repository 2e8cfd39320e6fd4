"""How the threads of the parallel time loop wait between its parallel regions (OpenMP setting).

The multi-threaded build runs on numba's OpenMP threading layer, with two parallel regions per
time step. A thread that sleeps at the barrier ending a region needs a wake-up call for the
next one, which on a virtual machine can cost more than the region itself; a thread that spins
a while before sleeping picks the next region up at once. libgomp reads its wait settings from
the environment once, when it is loaded (at the process's first parallel run), so they must be
in place before then: :meth:`dem_core.Simulation.run` calls :func:`set_default_wait_policy`
before every multi-threaded run. Spinning threads keep their cores busy, so more than one thread
is for cores the run has to itself. The setting changes the timing only, never the results.
"""

from __future__ import annotations

import os

#: Busy-wait iterations of an idle OpenMP thread before it sleeps (a few milliseconds).
SPIN_COUNT = 100_000
#: The environment variables by which a user chooses the wait policy; either one wins.
USER_SETTINGS = ("GOMP_SPINCOUNT", "OMP_WAIT_POLICY")


def set_default_wait_policy() -> bool:
    """Set ``GOMP_SPINCOUNT`` to :data:`SPIN_COUNT` unless the user chose a wait policy.

    Takes effect only when called before the process's first parallel region (libgomp reads
    the variable when it is loaded); later calls change nothing that runs.

    Returns
    -------
    bool
        True if this call set the variable, False if ``GOMP_SPINCOUNT`` or
        ``OMP_WAIT_POLICY`` was already in the environment.
    """
    if any(name in os.environ for name in USER_SETTINGS):
        return False
    os.environ["GOMP_SPINCOUNT"] = str(SPIN_COUNT)
    return True

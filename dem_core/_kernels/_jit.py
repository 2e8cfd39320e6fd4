"""The one place where the JIT flags of every DEM kernel are set.

``cache=True`` keeps compilation (10-20 s for the time loop) out of every run but the first;
``error_model="numpy"`` drops the Python zero-division checks from the hot loops (a division by
zero gives inf/nan like NumPy instead of raising); ``fastmath`` stays off because it gained
0-3.5 % in the prototype (DEM_NOTES 2) and would break bitwise restart reproducibility. Even
FMA contraction alone (``fastmath={"contract"}``: +3-5 % on slab_silo, 2026-12-15) breaks
``test_checkpoint_restart_is_bitwise``: the same expression is contracted differently where
LLVM inlines it into different callers (the set-up force pass and the time loop).

Caveat of ``cache=True``: numba invalidates a cached function when its own source file changes,
not when a jitted callee in another file does. After editing a kernel, delete
``dem_core/_kernels/__pycache__`` (otherwise callers may keep the old callee compiled in).
"""

from __future__ import annotations

import numba

JIT_OPTIONS: dict[str, object] = {
    "cache": True,
    "nogil": True,
    "fastmath": False,
    "error_model": "numpy",
    "boundscheck": False,
}


def jit(fn):
    """Compile ``fn`` serially with the project's flags."""
    return numba.njit(**JIT_OPTIONS)(fn)


def jit_parallel(fn):
    """Compile ``fn`` with ``parallel=True`` (``prange`` loops) and the project's flags."""
    return numba.njit(parallel=True, **JIT_OPTIONS)(fn)


def jit_norc(fn):
    """Like :func:`jit`, without numba's reference counting (``_nrt=False``).

    For hot helpers that index arrays but never allocate one: numba increments and decrements
    the reference count of every array argument (an atomic ``lock`` operation, a pipeline
    barrier) on each call it cannot prove redundant. ``wall_geometry``, called per wall
    candidate, did so with its wall table on every call (seen in its disassembly; the
    refcount stubs took 14 % of all samples of the pair loop before this and the law tuples,
    perf, slab_silo, 2026-12-15). Allocating inside such a function fails to compile.
    """
    return numba.njit(_nrt=False, **JIT_OPTIONS)(fn)


def jit_inline(fn):
    """Like :func:`jit`, and inlined into its callers at the numba IR level (hot helpers)."""
    return numba.njit(inline="always", **JIT_OPTIONS)(fn)

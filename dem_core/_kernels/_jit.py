"""The one place where the JIT flags of every DEM kernel are set.

``cache=True`` keeps compilation (10-20 s for the time loop) out of every run but the first;
``error_model="numpy"`` drops the Python zero-division checks from the hot loops (a division by
zero gives inf/nan like NumPy instead of raising); ``fastmath`` stays off because it breaks
bitwise restart reproducibility: even FMA contraction alone (``fastmath={"contract"}``)
contracts the same expression differently where LLVM inlines it into different callers (the
set-up force pass and the time loop), which ``test_checkpoint_restart_is_bitwise`` detects.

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
    barrier) on each call it cannot prove redundant, e.g. ``wall_geometry``'s wall table once
    per wall candidate. Allocating inside such a function fails to compile.
    """
    return numba.njit(_nrt=False, **JIT_OPTIONS)(fn)


def jit_inline(fn):
    """Like :func:`jit`, and inlined into its callers at the numba IR level (hot helpers)."""
    return numba.njit(inline="always", **JIT_OPTIONS)(fn)

"""Finding and loading the LAMMPS library: the optional ``lammps`` package, its MPI, its errors.

The PyPI wheel (``python -m pip install "lammps[mpi]"``) is optional: nothing else in the
toolkit needs it, and every entry point that does names the install command when it is missing.
"""

from __future__ import annotations

import ctypes
import shutil
from pathlib import Path
from types import ModuleType

from rom.case import CaseError

#: How the backend is installed (named in the error when the ``lammps`` package is missing).
INSTALL_COMMAND = 'python -m pip install "lammps[mpi]"'


class LammpsError(CaseError):
    """A simulation cannot be exported to LAMMPS as asked (what is wrong and what is allowed)."""


class LammpsUnavailableError(ImportError):
    """The ``lammps`` Python package is not installed in this environment."""


def import_lammps() -> ModuleType:
    """Import and return the ``lammps`` module, or raise :class:`LammpsUnavailableError`.

    The PyPI wheel links MPICH's ``libmpi.so.12`` from the ``mpich`` wheel, which the dynamic
    loader does not find by itself: it is loaded first (globally) when that wheel is present.
    """
    _preload_mpich()
    try:
        import lammps
    except ImportError as exc:  # also OSError-like failures surface as ImportError here
        raise LammpsUnavailableError(
            f"the LAMMPS backend needs the 'lammps' Python package ({exc}); install it into "
            f"this environment with: {INSTALL_COMMAND}"
        ) from exc
    except OSError as exc:
        raise LammpsUnavailableError(
            f"the 'lammps' package is installed but its library does not load ({exc}); "
            f"reinstall with the MPI extra: {INSTALL_COMMAND}"
        ) from exc
    return lammps


def lammps_available() -> bool:
    """True if :func:`import_lammps` succeeds."""
    try:
        import_lammps()
    except LammpsUnavailableError:
        return False
    return True


def _mpich_libdir() -> Path | None:
    from importlib import metadata

    try:
        files = metadata.files("mpich") or []
    except metadata.PackageNotFoundError:
        return None
    for p in files:
        if str(p).endswith("libmpi.so.12"):
            return Path(str(p.locate())).resolve().parent
    return None


def _preload_mpich() -> None:
    lib = _mpich_libdir()
    if lib is not None and (lib / "libmpi.so.12").exists():
        ctypes.CDLL(str(lib / "libmpi.so.12"), mode=ctypes.RTLD_GLOBAL)


def lmp_executable() -> Path:
    """The ``lmp`` binary shipped inside the ``lammps`` package (for ``mpirun``)."""
    lammps = import_lammps()
    exe = Path(lammps.__file__).resolve().parent / "lmp"
    if not exe.exists():
        found = shutil.which("lmp")
        if found is None:
            raise LammpsUnavailableError(f"no lmp executable next to {lammps.__file__} or on PATH")
        exe = Path(found)
    return exe


def lammps_version() -> dict:
    """Version of the installed LAMMPS (``lammps.__version__``, e.g. 20250722) and its package."""
    from importlib import metadata

    lammps = import_lammps()
    try:
        pkg = metadata.version("lammps")
    except metadata.PackageNotFoundError:
        pkg = "unknown"
    return {"lammps": int(getattr(lammps, "__version__", 0)), "package": pkg}

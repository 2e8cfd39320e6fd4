"""shaftrom: reduced-order and surrogate modelling of direct-reduction shaft furnaces.

The ``rom`` package is the toolkit, in folders that follow the pipeline: ``case`` (the one case
model), ``physics`` (closed forms), ``measured`` (the exchange format), ``engines`` (FEM, DEM and
LAMMPS adapters), ``sweeps`` (dataset jobs), ``surrogate``, ``optimise``, ``validation``, ``loop``
(the measured-data loop), ``reporting``, ``pipeline`` (the main job) and ``cli``. The engines
``fem_core`` and ``dem_core`` never import ``rom``.

A notebook needs one import::

    import rom
    case = rom.demonstrator_case()
    run = rom.run_fem(case)
    data = rom.load_dataset("dataset.h5")
    model = rom.Surrogate.load("model")

The names below are loaded on first use, so ``import rom`` stays cheap (no torch, no gmsh).
"""

from __future__ import annotations

import importlib

from rom._version import __version__

#: Public name -> module that defines it.
_API = {
    "Case": "rom.case.model",
    "CaseError": "rom.case.validate",
    "demonstrator_case": "rom.case.defaults",
    "tube_case": "rom.case.defaults",
    "load_measured": "rom.measured.reader",
    "MeasuredData": "rom.measured.schema",
    "compare_closed_form": "rom.measured.baselines",
    "run_fem": "rom.engines.fem_run",
    "FemRun": "rom.engines.fem_run",
    "run_shaft": "rom.engines.dem_shaft",
    "tube_discharge": "rom.engines.dem_tube",
    "load_spec": "rom.sweeps.spec",
    "parse_spec": "rom.sweeps.spec",
    "generate": "rom.sweeps.runner",
    "load_dataset": "rom.sweeps.store",
    "Dataset": "rom.sweeps.store",
    "Surrogate": "rom.surrogate.ensemble",
    "TrainConfig": "rom.surrogate.ensemble",
    "train": "rom.surrogate.ensemble",
    "run_check": "rom.surrogate.check",
    "fit_multifidelity": "rom.surrogate.multifidelity",
    "Goal": "rom.optimise.study",
    "compare": "rom.validation.compare",
    "calibrate_fem": "rom.validation.compare",
    "run_measured": "rom.loop",
    "LoopSettings": "rom.loop.engine",
    "run_main_job": "rom.pipeline",
}

__all__ = ["__version__", *_API]


def __getattr__(name: str) -> object:
    """Load a public name from its module on first use."""
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'rom' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)

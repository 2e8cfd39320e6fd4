"""shaftrom: reduced-order and surrogate modelling of direct-reduction shaft furnaces.

The ``rom`` package is the toolkit: the one case model (geometry, material, operating point),
the measured-data store, closed-form physics, and the command line. The solver engines live in
``fem_core`` and ``dem_core`` and never import ``rom``.
"""

__version__ = "0.1.0"

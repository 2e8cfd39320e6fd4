"""Engine adapters: one-way translations of a case into fem_core, dem_core and LAMMPS, and their
runs."""

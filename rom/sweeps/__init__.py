"""Dataset jobs: sweep specifications, the solvers they run, the HDF5 store and the Dask runner."""

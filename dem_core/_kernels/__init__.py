"""All numba code of dem_core: arrays in, arrays out, no objects, no I/O (flags in ``_jit``)."""

"""Model versus full solver: FEM against DEM, calibration to a DEM run, benchmark cases."""

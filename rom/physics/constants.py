"""Physical constants shared by every model (SI units)."""

#: Standard gravity [m/s^2].
G = 9.80665

"""``python -m rom`` runs the shaftrom command line."""

import sys

from rom.cli import main

if __name__ == "__main__":  # worker processes spawned by Dask re-import this module
    sys.exit(main())

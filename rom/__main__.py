"""``python -m rom`` runs the shaftrom command line."""

import sys

from rom.cli import main

sys.exit(main())

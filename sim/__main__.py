"""``python -m sim``: the same as ``fleet-sim``."""

import sys

from sim.process import cli

sys.exit(cli())

"""``python -m fleet``: the same as ``fleet``."""

import sys

from fleet.cli import cli

sys.exit(cli())

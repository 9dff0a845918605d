"""``python -m fleet``: the same as ``fleet``."""

import sys

from fleet.entry import cli

sys.exit(cli())

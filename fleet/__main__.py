"""``python -m fleet``: the same as ``fleet``."""

import sys

from lab.entry import cli

sys.exit(cli())

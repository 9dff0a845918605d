"""python -m robot_guard."""

import sys

from robot_guard.process import cli

sys.exit(cli())

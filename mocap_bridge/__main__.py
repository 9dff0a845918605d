"""``python -m mocap_bridge``: the same as ``mocap-bridge``."""

import sys

from mocap_bridge.process import cli

sys.exit(cli())

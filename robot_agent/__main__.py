"""``python -m robot_agent``: the robot-agent process (see robot_agent.process)."""

import sys

from robot_agent.process import cli

sys.exit(cli())

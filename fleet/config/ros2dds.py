"""A robot's zenoh-bridge-ros2dds configuration: only its own cmd_vel, on loopback only.

The details are in docs/hardware.md, "`fleet/config/ros2dds.py`".
"""

from __future__ import annotations

import json
import re

from fleet.config.schema import Team
from fleet.wire.ros2 import cmd_vel_key

BRIDGE_VERSION = "1.x"
"""The zenoh-bridge-ros2dds series these files are written for."""

DEFAULT_LISTEN = "tcp/127.0.0.1:7448"
"""Where a robot's bridge listens: loopback, beside no other Zenoh router on the robot."""

INTERFACE_KINDS = (
    "publishers",
    "subscribers",
    "service_servers",
    "service_clients",
    "action_servers",
    "action_clients",
)
"""The kinds of ROS 2 interface the bridge's ``allow`` table lists, each a list of regexes."""

_ROS_NAME = re.compile(r"/[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")


def cmd_vel_topic(namespace: str) -> str:
    """The ROS 2 topic ``/NAMESPACE/cmd_vel``; ValueError for a namespace that is not a ROS 2
    name (so the topic is also a regex that matches only itself)."""
    topic = "/" + cmd_vel_key(namespace)
    if not _ROS_NAME.fullmatch(topic):
        raise ValueError(f"namespace {namespace!r}: not a ROS 2 name (letters, digits, _ and /)")
    return topic


def bridge_config(
    namespace: str, *, domain: int = 0, listen: str = DEFAULT_LISTEN
) -> dict[str, object]:
    """The bridge's configuration for the robot of ROS 2 ``namespace``."""
    allow: dict[str, list[str]] = {kind: [] for kind in INTERFACE_KINDS}
    allow["subscribers"] = [cmd_vel_topic(namespace)]
    return {
        "plugins": {"ros2dds": {"domain": domain, "allow": allow}},
        "mode": "router",
        "listen": {"endpoints": [listen]},
        "connect": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }


def render(team: Team, robot_id: str, *, listen: str = DEFAULT_LISTEN) -> str:
    """``DIR/<robot_id>.json5``: a header saying what it is, then the configuration."""
    if team.ros2.keys != "bridge":
        raise ValueError(
            f'[ros2] keys = "{team.ros2.keys}": the robots run no zenoh-bridge-ros2dds'
        )
    robot = team.robot(robot_id)
    if robot.namespace is None:
        raise ValueError(f"robot {robot_id!r} has no namespace: it has no cmd_vel to bridge")
    config = bridge_config(robot.namespace, domain=team.ros2.domain, listen=listen)
    header = (
        f"// zenoh-bridge-ros2dds {BRIDGE_VERSION} on robot {robot_id} of team {team.name} "
        f"(namespace {robot.namespace}): only {cmd_vel_topic(robot.namespace)} is bridged,\n"
        f"// from the Zenoh key {cmd_vel_key(robot.namespace)} its guard puts; it listens on "
        f"{listen} only. Written by\n"
        "// scripts/ros2dds_configs.py from the fleet file: edit that and run it again "
        "(docs/hardware.md).\n"
    )
    return header + json.dumps(config, indent=2) + "\n"


def parse(text: str) -> dict[str, object]:
    """A file :func:`render` wrote, read back (its ``//`` header lines dropped)."""
    body = "\n".join(ln for ln in text.splitlines() if not ln.lstrip().startswith("//"))
    value = json.loads(body)
    if not isinstance(value, dict):
        raise ValueError("not a JSON object")
    return value

"""Key expressions of the fleet protocol, built in one place: one function per key, each
checking the names it puts in (fleet, robot ids).

Everything of one fleet lives under ``fleet/{fleet}/``; docs/protocol.md ("Key expressions")
lists every key, who puts it and what it carries.
"""

from __future__ import annotations

import re

DEFAULT_FLEET = "default"
"""The fleet of a process given no ``--fleet`` and no fleet file (a scenario has no fleet name:
``fleet up`` runs it as this fleet unless told another)."""

ROOT = "fleet"

# One key chunk: no separators, wildcards or the characters Zenoh reserves in key expressions.
_CHUNK = re.compile(r"^[A-Za-z0-9_.\-]+$")


def check_name(kind: str, name: str) -> str:
    """Return ``name`` if it can be one chunk of a key expression, else raise ValueError."""
    if not _CHUNK.match(name):
        raise ValueError(
            f"{kind} {name!r} must be letters, digits, '_', '-' or '.' (it becomes a key chunk)"
        )
    return name


def prefix(fleet: str) -> str:
    return f"{ROOT}/{check_name('fleet name', fleet)}"


def everything(fleet: str) -> str:
    """Every key of one fleet, for recorders and outside tools."""
    return f"{prefix(fleet)}/**"


def frame(fleet: str) -> str:
    return f"{prefix(fleet)}/mocap/frame"


def truth(fleet: str) -> str:
    return f"{prefix(fleet)}/sim/truth"


def cmd(fleet: str, robot: str) -> str:
    return f"{prefix(fleet)}/robots/{check_name('robot id', robot)}/cmd"


def telemetry(fleet: str, robot: str) -> str:
    return f"{prefix(fleet)}/robots/{check_name('robot id', robot)}/telemetry"


def alive(fleet: str, robot: str) -> str:
    return f"{prefix(fleet)}/robots/{check_name('robot id', robot)}/alive"


def base(fleet: str, robot: str) -> str:
    return f"{prefix(fleet)}/robots/{check_name('robot id', robot)}/base"


def guard(fleet: str, robot: str) -> str:
    """The guard's state key and, in the liveliness space, its token."""
    return f"{prefix(fleet)}/robots/{check_name('robot id', robot)}/guard"


def scan(fleet: str, robot: str) -> str:
    return f"{prefix(fleet)}/robots/{check_name('robot id', robot)}/scan"


def tracks(fleet: str, robot: str) -> str:
    return f"{prefix(fleet)}/robots/{check_name('robot id', robot)}/tracks"


def view(fleet: str, robot: str) -> str:
    """The robot's view: a ``Frame`` of the bridge's robots and its tracker's fused targets."""
    return f"{prefix(fleet)}/robots/{check_name('robot id', robot)}/view"


def all_tracks(fleet: str) -> str:
    """Every robot's tracks: what a tracker that shares subscribes to."""
    return f"{prefix(fleet)}/robots/*/tracks"


def estop(fleet: str) -> str:
    return f"{prefix(fleet)}/estop"


def latch(fleet: str) -> str:
    """The latched e-stop state (a heartbeat, and a queryable)."""
    return f"{prefix(fleet)}/estop/latch"


ALL_ESTOPS = f"{ROOT}/*/estop"
"""Every fleet's e-stop key: what the latch holder subscribes to."""
ALL_LATCHES = f"{ROOT}/*/estop/latch"
ALL_GUARDS = f"{ROOT}/*/robots/*/guard"
"""Every fleet's guards' tokens: how the latch holder learns a fleet before its first e-stop."""


def fleet_of(key: str) -> str | None:
    """The fleet name in ``fleet/{fleet}/...``, or None for another key."""
    parts = key.split("/")
    if len(parts) >= 3 and parts[0] == ROOT:
        return parts[1]
    return None


def all_bases(fleet: str) -> str:
    return f"{prefix(fleet)}/robots/*/base"


def all_guards(fleet: str) -> str:
    return f"{prefix(fleet)}/robots/*/guard"


def recorder_alive(fleet: str) -> str:
    return f"{prefix(fleet)}/recorder/alive"


def all_cmds(fleet: str) -> str:
    return f"{prefix(fleet)}/robots/*/cmd"


def all_telemetry(fleet: str) -> str:
    return f"{prefix(fleet)}/robots/*/telemetry"


def all_alive(fleet: str) -> str:
    return f"{prefix(fleet)}/robots/*/alive"


def robot_of(key: str) -> str | None:
    """The robot id in ``fleet/{fleet}/robots/{id}/...``, or None for another key."""
    parts = key.split("/")
    if len(parts) >= 5 and parts[0] == ROOT and parts[2] == "robots":
        return parts[3]
    return None

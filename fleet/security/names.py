"""The members of a fleet: the common names of their certificates (an interface).

``router``, ``bridge``, ``sim``, ``recorder``, ``operator``, and ``agent-<id>`` and
``guard-<id>`` for each robot. No heavy imports: a robot's guard loads this to know its name.
"""

from __future__ import annotations

from collections.abc import Sequence

from fleet.wire import keys

ROUTER = "router"
BRIDGE = "bridge"
SIM = "sim"
RECORDER = "recorder"
OPERATOR = "operator"
FIXED = (ROUTER, BRIDGE, SIM, RECORDER, OPERATOR)


def agent(robot: str) -> str:
    """The common name of robot ``robot``'s agent."""
    return f"agent-{keys.check_name('robot id', robot)}"


def guard(robot: str) -> str:
    """The common name of robot ``robot``'s guard."""
    return f"guard-{keys.check_name('robot id', robot)}"


def members(robots: Sequence[str]) -> tuple[str, ...]:
    """Every common name of a fleet with these robots: the fixed members, then each robot's
    agent and guard."""
    return FIXED + tuple(cn for r in robots for cn in (agent(r), guard(r)))


def tls_endpoint(endpoint: str) -> str:
    """``endpoint`` on ``tls/``: ``tcp/HOST:PORT`` becomes ``tls/HOST:PORT``; a ``tls/`` one is
    kept; any other protocol is a ValueError."""
    protocol, sep, address = endpoint.partition("/")
    if not sep or not address or protocol not in ("tcp", "tls"):
        raise ValueError(f"expected a tcp/ or tls/ endpoint HOST:PORT, got {endpoint!r}")
    return f"tls/{address}"

"""The fleet-file hash: which settings a process runs, in 12 hex digits.

Each agent, guard and bridge puts the hash of the team it loaded in what it publishes
(``Telemetry.team_hash``, ``GuardState.team_hash``, ``Frame.team_hash``), so ``fleet status`` can
flag a robot whose copy of the fleet file differs from the bridge's. The hash is of the
validated :class:`~fleet.config.schema.Team`, not of the file's text: formatting, comments, the
order of tables and ``1`` against ``1.0`` do not change it, while any setting does (a gain, a
limit, a robot's pose or model, the rate, the safety filter, the arena, a ``--set``).

The details are in docs/protocol.md, "`fleet/config/digest.py`".
"""

from __future__ import annotations

import hashlib

import msgspec

from fleet.config.schema import Team

HASH_CHARS = 12  # hex digits of sha256 kept: 48 bits, far beyond the copies a lab has

_LOCAL = ("router", "security_dir")  # Team fields about the machine, not the fleet's behaviour


def canonical(team: Team) -> bytes:
    """The team's settings as canonical JSON: every field but the machine-local ones, by name,
    each table's fields in schema order, numbers as msgspec writes them (shortest round-trip)."""
    settings = {k: v for k, v in team._asdict().items() if k not in _LOCAL}
    return msgspec.json.encode(settings)


def team_hash(team: Team) -> str:
    """The first :data:`HASH_CHARS` hex digits of the sha256 of :func:`canonical`."""
    return hashlib.sha256(canonical(team)).hexdigest()[:HASH_CHARS]

"""``--dry-run``: what a long-running process would run, checked, without running it.

Every long-running command (``robot-agent``, ``robot-guard``, ``mocap-bridge``, ``fleet-sim``,
``fleet router``, ``fleet record``, ``fleet up``) takes ``--dry-run``: it parses and checks
everything a real start checks (its files, the ``--tls`` key files, the endpoints, the source),
prints one line on stdout saying what it would run, and exits 0, without opening a Zenoh
session. A problem is the same one line, and exit status 2, as in a real start. The systemd
units in ``deploy/systemd`` and the commands in ``docs/hardware.md`` are checked this way
(``tests/test_deploy.py``, ``tests/test_docs_commands.py``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import zenoh

PREFIX = "dry run:"


def add_dry_run(parser: argparse.ArgumentParser) -> None:
    """The ``--dry-run`` flag."""
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help="check the arguments and files as a real start would, print one line saying what "
        "would run, and exit 0 (2 for a problem) without opening a Zenoh session",
    )


def _get(config: zenoh.Config, key: str) -> object:
    try:
        return json.loads(config.get_json(key))
    except (zenoh.ZError, ValueError):
        return None


def _endpoints(value: object, mode: str) -> list[str]:
    """Endpoints as zenoh keeps them: a list, or a table of lists by mode."""
    if isinstance(value, dict):
        value = value.get(mode, [])
    return [str(e) for e in value] if isinstance(value, list) else []


def session(config: zenoh.Config) -> str:
    """How a session opened from ``config`` would join, e.g. ``client of tls/10.0.0.1:7447 as
    guard-r1`` (the member is the common name of the TLS certificate it would show)."""
    mode = str(_get(config, "mode") or "peer")
    connect = _endpoints(_get(config, "connect/endpoints"), mode)
    certificate = _get(config, "transport/link/tls/connect_certificate")
    member = f" as {Path(str(certificate)).stem}" if certificate else ""
    if mode == "client":
        return f"client of {', '.join(connect) or 'a scouted router'}{member}"
    listen = _endpoints(_get(config, "listen/endpoints"), mode)
    text = f"{mode} listening on {', '.join(listen) or 'nothing'}"
    if connect:
        text += f", connected to {', '.join(connect)}"
    if _get(config, "scouting/multicast/enabled") is False:
        text += ", no multicast scouting"
    return text + member


def line(program: str, what: str) -> str:
    """The one line a dry run prints."""
    return f"{PREFIX} {program} {what}"


def say(program: str, what: str) -> None:
    print(line(program, what), flush=True)

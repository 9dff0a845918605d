"""The exit status of every fleet process, one set for all of them.

``fleet-sim``, ``mocap-bridge``, ``robot-agent`` and the ``fleet`` command (``fleet up``,
``fleet router``, ``fleet record``, ...) each return one of these from their ``cli``.
"""

from __future__ import annotations

from typing import Final

OK: Final = 0
"""Done: the run finished, or SIGINT/SIGTERM stopped a process that runs until stopped."""

FAILURE: Final = 1
"""Something failed at run time: the Zenoh session, or a process ``fleet up`` depends on."""

USAGE: Final = 2
"""Bad arguments or files, said in one line (argparse exits with 2 as well)."""

NOT_ALIVE: Final = 3
"""``fleet-sim --start-when-alive`` gave up waiting for the agents' liveliness tokens."""

INTERRUPTED: Final = 130
"""Ctrl-C or SIGTERM ended a run before it was over (``fleet up``): 128 + SIGINT, as a shell
reports it."""

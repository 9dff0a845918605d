"""The ``fleet`` console script: ``fleet stop`` and ``fleet go`` straight to their small module,
everything else through :func:`lab.cli.cli`, which imports a command's modules only when that
command runs (an e-stop must not wait even for the parser of the others). ``fleet --help``,
``fleet status`` and ``fleet stop``/``go`` run on the core install (a robot's computer, an
operator's laptop); a command that needs an extra that is not installed says, in one line,
which one."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from fleet.node.exits import FAILURE
from fleet.node.extras import missing_extra

FAST = ("stop", "go")


def cli(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] in FAST:
        from lab.live.estop import main

        return main(args)
    from lab.cli import cli as full

    try:
        return full(args)
    except ModuleNotFoundError as err:  # the core only (docs/install.md)
        line = missing_extra(err, f"fleet {args[0]}" if args else "fleet")
        if line is None:
            raise
        print(line, file=sys.stderr)
        return FAILURE

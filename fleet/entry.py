"""The ``fleet`` console script: ``fleet stop`` and ``fleet go`` straight to their small module,
everything else through :func:`fleet.cli.cli` (whose imports take about 2 s: numpy, scipy,
rerun, matplotlib; an e-stop must not wait for them)."""

from __future__ import annotations

import sys
from collections.abc import Sequence

FAST = ("stop", "go")


def cli(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] in FAST:
        from fleet.live.estop import main

        return main(args)
    from fleet.cli import cli as full

    return full(args)

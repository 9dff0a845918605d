"""Rerun's own log lines: its Rust side reads ``RUST_LOG`` (and ``NO_COLOR``) once, when
``rerun`` is first imported, and writes to stderr, in ANSI colours by default.

``fleet record`` writes its file without rerun's footer on purpose (docs/recording.md: the
footer's manifest would grow with the run), and rerun warns about exactly that each time
(``FileSink (...): `write_footer=false` ...``): a line in every ``fleet up`` log that says
nothing wrong. :func:`import_rerun` imports rerun with that one target's warnings off (its
errors still shown) and, when stderr is not a terminal, without colours; every other rerun
warning and error still reaches the log. The environment is as it was afterwards, so the
fleet's child processes see the user's own ``RUST_LOG``.
"""

from __future__ import annotations

import importlib
import os
import sys

FOOTER_TARGET = "re_log_encoding::rrd::file_sink"  # the target of the write_footer warning
DEFAULT_FILTER = "warn"  # rerun's own level when RUST_LOG is not set


def rust_log(current: str | None) -> str:
    """The ``RUST_LOG`` rerun is imported with: ``current`` (rerun's default, warn, when it is
    unset or empty) with the file sink's warnings off, unless ``current`` names that target
    itself (then it is the user's choice and kept)."""
    if current and FOOTER_TARGET in current:
        return current
    return f"{current or DEFAULT_FILTER},{FOOTER_TARGET}=error"


def import_rerun() -> None:
    """Import rerun (once per process) under :func:`rust_log`'s filter, and with
    ``NO_COLOR=1`` when stderr is not a terminal and the user did not set it."""
    if "rerun" in sys.modules:
        return
    saved = {name: os.environ.get(name) for name in ("RUST_LOG", "NO_COLOR")}
    os.environ["RUST_LOG"] = rust_log(saved["RUST_LOG"])
    if saved["NO_COLOR"] is None and not sys.stderr.isatty():
        os.environ["NO_COLOR"] = "1"
    try:
        importlib.import_module("rerun")
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value

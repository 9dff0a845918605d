"""The package's extras (``pyproject.toml``, docs/install.md) by the modules they bring, and the
one line a command says when the extra it needs is not installed.

A robot's computer installs the core only (robot-agent, robot-guard, ``fleet stop``/``go``);
the rest of ``fleet`` and some mocap-bridge sources import an extra's module, and without it
say which extra to install instead of a traceback.
"""

from __future__ import annotations

from typing import Final

PACKAGE: Final = "encirclement-fleet"

EXTRA_OF: Final = {
    "rerun": "viz",
    "pyarrow": "viz",
    "matplotlib": "viz",
    "qtm_rt": "mocap",
    "motioncapture": "mocap",
    "psutil": "sim",
    "pybullet": "sim",
    "scipy": "tracking",
}
"""Top-level module -> the extra that installs it (tests/test_install.py holds it to
``pyproject.toml``)."""


def missing_extra(err: ModuleNotFoundError, what: str) -> str | None:
    """``WHAT needs the [EXTRA] extra (no module NAME): pip install 'encirclement-fleet[EXTRA]'``
    when ``err`` is about a module of an extra; None for any other missing module."""
    name = (err.name or "").partition(".")[0]
    extra = EXTRA_OF.get(name)
    if extra is None:
        return None
    return needs_extra(what, extra, name)


def needs_extra(what: str, extra: str, module: str) -> str:
    """The one line of :func:`missing_extra` for an extra and module named by the caller (a
    mocap source declares its own, :class:`mocap_bridge.source.Vendor`)."""
    return (
        f"{what} needs the [{extra}] extra (no module {module!r} here): "
        f"pip install '{PACKAGE}[{extra}]' (docs/install.md)"
    )

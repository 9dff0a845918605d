"""The mocap source registry: the ``VENDOR`` of every ``mocap_bridge/*_source.py`` module.

Found by scanning this package for modules named ``*_source`` (so a new vendor is that one
file; importing one is cheap, since a vendor imports its library only once chosen) and listed
by ``rank``. The bridge's ``--source`` choices, help and errors, the rig file's ``[source]
kind`` (:func:`load_rig`: the core's rig file leaves ``kind`` to the apps, since the core
imports no app) and ``fleet check-rig`` all read it. docs/rig-file.md#a-new-mocap-vendor.
"""

from __future__ import annotations

import functools
import importlib
import os
import pkgutil
from collections.abc import Sequence

import zenoh

import mocap_bridge
from fleet.config import rig as core_rig
from fleet.config.loader import ConfigError
from fleet.config.rig import Rig, RigSource
from fleet.wire.messages import LogFn
from mocap_bridge.source import RawCallback, Source, SourceError, SourceOptions, Vendor


@functools.cache
def vendors() -> dict[str, Vendor]:
    """Every vendor by kind, in rank order."""
    found: list[Vendor] = []
    for module in pkgutil.iter_modules(mocap_bridge.__path__):
        if not module.name.endswith("_source"):
            continue
        vendor = getattr(importlib.import_module(f"mocap_bridge.{module.name}"), "VENDOR", None)
        if not isinstance(vendor, Vendor):
            raise TypeError(f"mocap_bridge.{module.name} declares no VENDOR (a source.Vendor)")
        found.append(vendor)
    kinds = [v.kind for v in found]
    twice = sorted({k for k in kinds if kinds.count(k) > 1})
    if twice:
        raise TypeError(f"mocap source kind {', '.join(twice)} is declared twice")
    return {v.kind: v for v in sorted(found, key=lambda v: (v.rank, v.kind))}


def vendor(kind: str) -> Vendor | None:
    """The vendor of ``--source KIND``, None for an unknown kind."""
    return vendors().get(kind)


def rig_kinds() -> list[str]:
    """The kinds a rig file's ``[source]`` may name (the vendors with a ``rig_field``)."""
    return [v.kind for v in vendors().values() if v.rig_field is not None]


def _listed(items: Sequence[str], last: str) -> str:
    return items[0] if len(items) < 2 else f"{', '.join(items[:-1])}{last}{items[-1]}"


def usages() -> str:
    """``sim, replay FILE, ... or csv FILE``: what ``--source`` takes, for its error."""
    return _listed([v.usage for v in vendors().values()], " or ")


def source_help() -> str:
    """``--source``'s help: each vendor's usage and what it is."""
    each = [f"{v.usage} ({v.help})" for v in vendors().values()]
    return "where frames come from (default: the rig file's [source], else sim): " + _listed(
        each, ", or "
    )


def option_help() -> str:
    """``--mocap-option``'s help: the options of each vendor that takes some."""
    each = [v.option_help for v in vendors().values() if v.option_help]
    return f"an option {_listed(each, ', or ')} (repeatable)"


def rig_problem(spec: RigSource) -> tuple[str, str] | None:
    """(field, problem) when a rig's ``[source]`` names no rig vendor or lacks its field."""
    found = vendor(spec.kind)
    if found is None or found.rig_field is None:
        return "source.kind", (
            f"expected one of {', '.join(map(repr, rig_kinds()))}, got {spec.kind!r}"
        )
    if not getattr(spec, found.rig_field):
        return "source", f"kind {spec.kind!r} needs {found.rig_needs}"
    return None


def rig_arg(spec: RigSource) -> str:
    """What follows ``--source KIND`` for a rig's ``[source]`` (its vendor's ``rig_field``)."""
    found = vendor(spec.kind)
    field = found.rig_field if found is not None else None
    if found is None or field is None:
        raise SourceError(f"rig source kind {spec.kind!r}: expected one of {rig_kinds()}")
    return str(getattr(spec, field))


def load_rig(path: str | os.PathLike[str], overrides: Sequence[str] = ()) -> Rig:
    """:func:`fleet.config.rig.load_rig`, and its ``[source]`` checked against the vendors:
    :class:`ConfigError` (one line, ``file: field: problem``) when it is not usable."""
    rig = core_rig.load_rig(path, overrides)
    problem = rig_problem(rig.source) if rig.source is not None else None
    if problem is not None:
        raise ConfigError(os.fspath(path), *problem)
    return rig


def check(kind: str, options: SourceOptions) -> str:
    """What source ``kind`` would stream (its vendor's check), or SourceError in one line."""
    found = vendor(kind)
    if found is None:
        raise SourceError(f"--source: expected {usages()}, got {kind}")
    return found.check(options)


def require(kind: str) -> Vendor:
    """The vendor of ``kind``; ValueError for an unknown kind (a caller's bug: the command
    lines are checked with :func:`check`)."""
    found = vendor(kind)
    if found is None:
        raise ValueError(f"unknown source {kind!r}, expected one of {', '.join(vendors())}")
    return found


def open_source(
    kind: str,
    session: zenoh.Session | None,
    fleet: str,
    options: SourceOptions,
    what: str | None = None,
) -> Source:
    """Source ``kind`` built by its vendor, its libraries imported first (SourceError ``WHAT
    needs the [EXTRA] extra ...`` without them; WHAT is ``--source KIND`` by default)."""
    found = require(kind)
    found.load(what if what is not None else f"--source {kind}")
    return found.open(session, fleet, options)


def open_rig_source(rig: Rig, raw: RawCallback, log: LogFn) -> Source:
    """The rig's ``[source]`` as the bridge builds it, with ``raw`` taking its poses (``fleet
    check-rig``)."""
    spec = rig.source
    if spec is None:
        raise SourceError(f"rig {rig.name!r} has no [source]")
    options = SourceOptions(
        arg=rig_arg(spec), rig=rig, mocap_options=tuple(spec.options.items()), log=log, raw=raw
    )
    return open_source(spec.kind, None, "", options, f"the rig's {spec.kind} source")

"""``mocap-bridge``: the one place poses enter the fleet.

Every frame a :class:`~mocap_bridge.source.Source` produces is published on
``fleet/{fleet}/mocap/frame`` with the same ``seq``, ``stamp`` and bodies and a fresh ``sent``
(wall clock at publication), straight from the source's callback: no queue, no extra thread.

Exit status: 0 on SIGINT/SIGTERM, 1 when the Zenoh session cannot be opened, 2 for bad flags.
"""

from __future__ import annotations

import argparse
import threading
import time
from collections.abc import Callable, Sequence

import msgspec
import zenoh

from fleet import keys
from fleet.messages import ENCODING, Frame, encode
from fleet.runtime import StopFlag, say
from fleet.zsession import add_zenoh_args, config_from_args
from mocap_bridge.sim_source import SimSource
from mocap_bridge.source import Source

NAME = "mocap-bridge"

EXIT_OK = 0
EXIT_ZENOH = 1
EXIT_USAGE = 2

SourceFactory = Callable[[zenoh.Session, str], Source]


def _log(message: str) -> None:
    say(NAME, message)


def _sim_source(session: zenoh.Session, fleet: str) -> Source:
    return SimSource(session, fleet, log=_log)


SOURCES: dict[str, SourceFactory] = {"sim": _sim_source}
"""Source name (``--source``) -> how to build it from the bridge's session and fleet name."""


class Forwarder:
    """The frame callback: republish each frame with ``sent`` set to now."""

    def __init__(self, publisher: zenoh.Publisher) -> None:
        self._publisher = publisher
        self._lock = threading.Lock()
        self.forwarded = 0

    def __call__(self, frame: Frame) -> None:
        out = msgspec.structs.replace(frame, sent=time.time())
        self._publisher.put(encode(out))
        with self._lock:
            self.forwarded += 1


def main(
    config: zenoh.Config,
    fleet: str,
    *,
    source: str = "sim",
    stop: StopFlag | None = None,
) -> int:
    """Bridge frames from the named source until stopped; the process's exit status."""
    make_source = SOURCES.get(source)
    if make_source is None:
        raise ValueError(f"unknown source {source!r}, expected one of {', '.join(SOURCES)}")
    if stop is None:
        stop = StopFlag()
    try:
        session = zenoh.open(config)
    except zenoh.ZError as err:
        _log(f"cannot open the zenoh session: {err}")
        return EXIT_ZENOH
    with (
        session,
        session.declare_publisher(keys.frame(fleet), encoding=zenoh.Encoding(ENCODING)) as pub,
        make_source(session, fleet) as frames,  # closed first: no forwarding after this block
    ):
        forwarder = Forwarder(pub)
        frames.start(forwarder)
        _log(f"forwarding frames from source {frames.name!r} to {keys.frame(fleet)}")
        while not stop.wait(1.0):
            pass
    _log(f"forwarded {forwarder.forwarded} frames, dropped {frames.dropped} malformed")
    return EXIT_OK


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=NAME,
        description="Motion-capture bridge: publishes every frame of a source on "
        "fleet/NAME/mocap/frame.",
    )
    p.add_argument(
        "--source", choices=tuple(SOURCES), default="sim",
        help="where frames come from (default: sim, the simulator's fleet/NAME/sim/truth)",
    )  # fmt: skip
    add_zenoh_args(p)
    return p


def cli(argv: Sequence[str] | None = None) -> int:
    stop = StopFlag()  # first, so that Ctrl-C while starting is a clean stop too
    args = parser().parse_args(argv)
    try:
        config = config_from_args(args)
    except zenoh.ZError as err:
        _log(f"bad zenoh configuration: {err}")
        return EXIT_USAGE
    return main(config, args.fleet, source=args.source, stop=stop)

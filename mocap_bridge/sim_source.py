"""The ``sim`` source: frames of the simulator's ground truth, from ``fleet/{fleet}/sim/truth``."""

from __future__ import annotations

import contextlib
import math
import threading
import time
from typing import TYPE_CHECKING

import zenoh

from fleet.node.closing import Closing
from fleet.wire import keys
from fleet.wire.messages import Frame, Inbox, LogFn
from mocap_bridge.source import FrameCallback, Source, SourceOptions, Vendor, repeated_ids

if TYPE_CHECKING:
    pass  # typing.Self from Python 3.11


class SimSource(Closing):
    """Subscribes ``keys.truth(fleet)`` on ``session``; hands each valid frame on, in order.

    The callback runs on the subscriber's thread; malformed payloads, and frames in which a
    body id appears twice, are counted in :attr:`dropped` and never reach it. Zenoh keeps
    delivering samples already queued for an indirect callback after ``undeclare``, so a lock
    and a flag make :meth:`close` wait for a callback in progress and keep any later one from
    reaching ``on_frame``.
    """

    name = "sim"

    def __init__(self, session: zenoh.Session, fleet: str, log: LogFn | None = None) -> None:
        self._session = session
        self._key = keys.truth(fleet)
        self._inbox = Inbox(Frame, log=log)
        self._log = log
        self._repeated = 0  # frames dropped for a repeated body id
        self._said = -math.inf  # monotonic time the last one was logged
        self._resources = contextlib.ExitStack()  # the subscriber, once started
        self._started = False
        self._lock = threading.Lock()
        self._closed = False

    @property
    def key(self) -> str:
        return self._key

    @property
    def dropped(self) -> int:
        return self._inbox.dropped + self._repeated

    def _refuse(self, frame: Frame, twice: list[str]) -> None:
        """Count a frame with repeated ids; say so at most once a second."""
        self._repeated += 1
        now = time.monotonic()
        if self._log is not None and now - self._said >= 1.0:
            self._said = now
            self._log(
                f"dropped frame {frame.seq} on {self._key}: body id "
                f"{', '.join(map(repr, twice))} appears twice ({self._repeated} so far)"
            )

    def start(self, on_frame: FrameCallback) -> None:
        if self._started or self._closed:
            raise RuntimeError("SimSource: already started or closed")
        inbox = self._inbox

        def on_sample(sample: zenoh.Sample) -> None:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            frame = inbox.decode(str(sample.key_expr), sample.payload.to_bytes())
            if frame is None:
                return
            twice = repeated_ids(frame.bodies)
            if twice:
                self._refuse(frame, twice)
                return
            with self._lock:
                if not self._closed:
                    on_frame(frame)

        self._resources.enter_context(self._session.declare_subscriber(self._key, on_sample))
        self._started = True

    def close(self) -> None:
        with self._lock:  # waits for a callback in progress
            self._closed = True
        self._resources.close()  # undeclares the subscriber; a no-op the second time


def _open(session: zenoh.Session | None, fleet: str, options: SourceOptions) -> Source:
    if session is None:
        raise ValueError("the sim source reads the fleet: it needs the bridge's session")
    return SimSource(session, fleet, log=options.log)


VENDOR = Vendor(
    kind="sim",
    rank=0,
    help="the simulator's fleet/NAME/sim/truth",
    check=lambda options: "the simulator's truth",
    open=_open,
    session=True,
)

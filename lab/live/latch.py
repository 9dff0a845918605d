"""The e-stop latch holder: where a guard that missed a stop learns it.

The details are in docs/protocol.md, "`lab/live/latch.py`".
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager

import msgspec
import zenoh

from fleet.wire import keys
from fleet.wire.messages import ENCODING, LATCH_RATE, EStop, Inbox, Latch, encode

log = logging.getLogger(__name__)


class LatchBook:
    """One fleet's latch, pure: e-stops in, the newest per robot out."""

    def __init__(self) -> None:
        self._all: EStop | None = None  # the newest all-robots stop or go
        self._named: dict[str, EStop] = {}  # per robot, a newer one that names it

    def apply(self, estop: EStop) -> bool:
        """Fold ``estop`` in; True when it changed what some robot is held to."""
        if not estop.robots:
            if self._all is not None and estop.seq <= self._all.seq:
                return False
            self._all = estop
            self._named = {r: e for r, e in self._named.items() if e.seq > estop.seq}
            return True
        changed = False
        for robot in estop.robots:
            held = self.for_robot(robot)
            if held is None or estop.seq > held.seq:
                self._named[robot] = estop
                changed = True
        return changed

    def for_robot(self, robot: str) -> EStop | None:
        named = self._named.get(robot)
        if named is not None and (self._all is None or named.seq > self._all.seq):
            return named
        return self._all

    def stops(self) -> list[EStop]:
        """The all-robots stop first, then each newer robot-named one, once each."""
        out: list[EStop] = [] if self._all is None else [self._all]
        seen = {id(e) for e in out}
        for estop in self._named.values():
            if id(estop) not in seen:
                seen.add(id(estop))
                out.append(estop)
        return out


class Holder:
    """Every fleet's latch on one session: thread-safe, heartbeats counted."""

    def __init__(self, holder: str = "") -> None:
        self.holder = holder
        self._books: dict[str, LatchBook] = {}
        self._lock = threading.Lock()
        self._beats = 0
        self.inbox: Inbox[EStop] = Inbox(EStop, log=log.warning)

    def on_estop(self, fleet: str, estop: EStop) -> bool:
        with self._lock:
            book = self._books.setdefault(fleet, LatchBook())
            return book.apply(estop)

    def learn(self, fleet: str) -> bool:
        """A fleet heard of (a guard's token): its latch is put from now on, empty until an
        e-stop. True when it is new."""
        with self._lock:
            if fleet in self._books:
                return False
            self._books[fleet] = LatchBook()
            return True

    def fleets(self) -> list[str]:
        with self._lock:
            return list(self._books)

    def latch(self, fleet: str, *, beat: bool = False) -> Latch:
        """The fleet's latch now (an empty one for a fleet never stopped or armed)."""
        with self._lock:
            if beat:
                self._beats += 1
            book = self._books.get(fleet)
            return Latch(
                fleet=fleet,
                stops=[] if book is None else book.stops(),
                seq=self._beats,
                holder=self.holder,
                sent=time.time(),
            )


def asked(key: str, fleets: Iterable[str]) -> list[str]:
    """The fleets, of ``fleets``, whose latch key a query on ``key`` asks for."""
    query = zenoh.KeyExpr(key)
    return [f for f in fleets if query.intersects(zenoh.KeyExpr(keys.latch(f)))]


def latched(fleet: str, estop: EStop) -> str:
    """The log line of a stop or go the latch took."""
    word = "stop" if estop.engaged else "go"
    who = ", ".join(estop.robots) or "every robot"
    return f"latched for fleet {fleet!r}: {word} (seq {estop.seq}) for {who}"


@contextmanager
def hold(session: zenoh.Session, rate: float = LATCH_RATE) -> Iterator[Holder]:
    """Hold every fleet's latch on ``session`` until the block ends: subscribe to
    ``fleet/*/estop``, answer ``fleet/*/estop/latch``, and put each known fleet's latch there
    at ``rate`` Hz."""
    holder = Holder(str(session.zid()))
    encoding = zenoh.Encoding(ENCODING)
    done = threading.Event()

    def on_estop(sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        key = str(sample.key_expr)
        fleet = keys.fleet_of(key)
        estop = holder.inbox.decode(key, sample.payload.to_bytes())
        if fleet is None or estop is None:
            return
        if holder.on_estop(fleet, estop):
            log.info(latched(fleet, estop))
            put(fleet)  # at once: a guard that reconnects now hears it

    def on_guard(sample: zenoh.Sample) -> None:
        fleet = keys.fleet_of(str(sample.key_expr))
        if sample.kind == zenoh.SampleKind.PUT and fleet is not None and holder.learn(fleet):
            put(fleet)

    def on_query(query: zenoh.Query) -> None:
        for fleet in asked(str(query.key_expr), holder.fleets()):
            query.reply(keys.latch(fleet), encode(holder.latch(fleet)), encoding=encoding)

    def put(fleet: str) -> None:
        try:
            latch = encode(holder.latch(fleet, beat=True))
            session.put(keys.latch(fleet), latch, encoding=encoding)
        except (zenoh.ZError, msgspec.EncodeError) as err:  # a closing session
            log.debug(f"latch put for {fleet!r}: {err}")

    def beat() -> None:
        period = 1.0 / rate
        while not done.wait(period):
            for fleet in holder.fleets():
                put(fleet)

    with (
        session.declare_subscriber(keys.ALL_ESTOPS, on_estop),
        session.declare_queryable(keys.ALL_LATCHES, on_query),
        session.liveliness().declare_subscriber(keys.ALL_GUARDS, on_guard, history=True),
    ):
        thread = threading.Thread(target=beat, name="latch", daemon=True)
        thread.start()
        try:
            yield holder
        finally:
            done.set()
            thread.join(timeout=2.0)

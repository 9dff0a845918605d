"""The e-stop latch (lab.live.latch): the newest stop or go per robot, and its holder's
heartbeat and answers on a real Zenoh session."""

from __future__ import annotations

import threading

import msgspec
import zenoh

from fleet.wire import keys
from fleet.wire.messages import EStop, Latch, encode
from lab.live.latch import LatchBook
from tests.conftest import wait_until


def estop(seq: int, engaged: bool, robots: list[str] | None = None) -> EStop:
    return EStop(seq=seq, stamp=0.0, engaged=engaged, robots=robots or [])


def held(book: LatchBook, robot: str) -> tuple[int, bool] | None:
    e = book.for_robot(robot)
    return None if e is None else (e.seq, e.engaged)


def test_an_all_robots_stop_holds_every_robot() -> None:
    book = LatchBook()
    assert book.apply(estop(5, True))
    assert held(book, "r1") == held(book, "r9") == (5, True)


def test_a_go_for_one_robot_after_a_stop_for_all_arms_only_it() -> None:
    book = LatchBook()
    book.apply(estop(5, True))
    book.apply(estop(6, False, ["r2"]))
    assert (held(book, "r1"), held(book, "r2")) == ((5, True), (6, False))
    assert [e.seq for e in book.stops()] == [5, 6]


def test_an_older_message_changes_nothing() -> None:
    book = LatchBook()
    book.apply(estop(9, True))
    assert not book.apply(estop(8, False))
    assert not book.apply(estop(7, False, ["r1"]))
    assert held(book, "r1") == (9, True)


def test_a_newer_all_robots_message_drops_the_older_named_ones() -> None:
    book = LatchBook()
    book.apply(estop(5, True, ["r1"]))
    book.apply(estop(6, False))
    assert held(book, "r1") == (6, False)
    assert [e.seq for e in book.stops()] == [6]


def test_the_message_form_gives_each_robot_the_same_as_the_book() -> None:
    book = LatchBook()
    for e in (estop(1, False), estop(2, True, ["r1", "r3"]), estop(3, False, ["r3"])):
        book.apply(e)
    latch = Latch(fleet="f", stops=book.stops())
    for robot in ("r1", "r2", "r3"):
        mine = latch.for_robot(robot)
        assert (None if mine is None else (mine.seq, mine.engaged)) == held(book, robot)


def test_the_holder_heartbeats_and_answers_what_it_latched(
    bus: zenoh.Session, fleet_name: str
) -> None:
    """The test router holds the latch (tests/conftest.py), as fleet router does."""
    got: list[Latch] = []
    lock = threading.Lock()
    decoder = msgspec.msgpack.Decoder(Latch)

    def on_latch(sample: zenoh.Sample) -> None:
        with lock:
            got.append(decoder.decode(sample.payload.to_bytes()))

    with bus.declare_subscriber(keys.latch(fleet_name), on_latch):
        bus.put(keys.estop(fleet_name), encode(estop(42, True, ["r2"])))

        def beats() -> list[Latch]:
            with lock:
                return [g for g in got if g.stops and g.stops[-1].seq == 42]

        wait_until(lambda: len(beats()) >= 5, 10.0, "five heartbeats holding the stop")
        seqs = [g.seq for g in beats()]
        assert seqs == sorted(seqs)
        replies = list(bus.get(keys.latch(fleet_name), timeout=2.0))
    answers = [decoder.decode(r.ok.payload.to_bytes()) for r in replies if r.ok is not None]
    assert len(answers) == 1
    mine = answers[0].for_robot("r2")
    assert mine is not None
    assert (mine.seq, mine.engaged, answers[0].for_robot("r1")) == (42, True, None)

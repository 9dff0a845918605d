"""The e-stop latch (lab.live.latch): the newest stop or go per robot, and its holder's
heartbeat and answers on a real Zenoh session."""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Iterator

import msgspec
import pytest
import zenoh

from fleet.wire import keys
from fleet.wire.messages import LATCH_RATE, EStop, Latch, encode
from lab.live.latch import Holder, LatchBook, asked, hold, latched
from tests.conftest import Recorder, never_within, wait_until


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


def test_an_older_or_equal_stop_for_a_robot_is_no_change_and_a_newer_one_is() -> None:
    book = LatchBook()
    assert book.apply(estop(5, True, ["r1", "r2"]))
    assert not book.apply(estop(5, False, ["r1"]))  # the same seq: the first one stays
    assert book.apply(estop(4, False, ["r3", "r1"]))  # r3 is new: a change (r1 is not)
    assert (held(book, "r1"), held(book, "r3")) == ((5, True), (4, False))
    assert book.apply(estop(5, False))  # the first all-robots one: it replaces those as old
    assert (held(book, "r1"), held(book, "r3")) == ((5, False), (5, False))
    assert [(e.seq, e.engaged) for e in book.stops()] == [(5, False)]  # as old: dropped
    assert not book.apply(estop(5, True))  # the same seq again
    assert book.apply(estop(6, False))
    assert not book.apply(estop(6, True))  # the same seq again
    assert [(e.seq, e.engaged) for e in book.stops()] == [(6, False)]


def test_an_all_robots_message_keeps_the_named_ones_newer_than_it() -> None:
    book = LatchBook()
    book.apply(estop(1, True))
    book.apply(estop(7, False, ["r1"]))
    book.apply(estop(5, True))  # newer than the first all-robots stop, older than r1's go
    assert (held(book, "r1"), held(book, "r2")) == ((7, False), (5, True))
    assert [e.seq for e in book.stops()] == [5, 7]


def test_a_message_naming_several_robots_is_in_the_stops_once() -> None:
    book = LatchBook()
    assert book.stops() == []
    both = estop(3, True, ["r1", "r2"])
    book.apply(both)
    assert book.stops() == [both]
    assert held(book, "r9") is None  # never named, no all-robots message: nothing held


def test_the_holder_keeps_one_book_per_fleet_and_counts_its_beats() -> None:
    assert Holder().holder == ""  # no holder id given
    holder = Holder("me")
    assert holder.fleets() == []
    assert holder.on_estop("a", estop(5, True))
    assert not holder.on_estop("a", estop(4, True))
    assert holder.learn("b")
    assert not holder.learn("b")
    assert not holder.learn("a")  # learnt by its e-stop: its book is kept
    assert holder.fleets() == ["a", "b"]
    assert holder.on_estop("b", estop(1, False, ["r1"]))  # b's book, empty until now
    assert holder.latch("b").stops == [estop(1, False, ["r1"])]
    before = time.time()
    first = holder.latch("a")
    assert (first.fleet, first.seq, first.holder, [e.seq for e in first.stops]) == (
        "a",
        0,
        "me",
        [5],
    )
    assert before <= first.sent <= time.time()
    assert [holder.latch("b", beat=True).seq for _ in range(3)] == [1, 2, 3]
    assert holder.latch("a").seq == 3  # one count for every fleet's beats; a look counts none
    never = holder.latch("never")
    assert (never.fleet, never.stops, never.seq, never.holder) == ("never", [], 3, "me")


def test_a_query_is_answered_for_each_fleet_its_key_asks_for() -> None:
    fleets = ["a", "b"]
    assert asked(keys.latch("a"), fleets) == ["a"]
    assert asked(keys.ALL_LATCHES, fleets) == ["a", "b"]
    assert asked("fleet/**", fleets) == ["a", "b"]
    assert asked(keys.estop("a"), fleets) == []  # not a latch key
    assert asked(keys.latch("c"), fleets) == []


def test_the_log_line_says_what_was_latched_for_whom() -> None:
    assert latched("lab", estop(7, True, ["r1", "r2"])) == (
        "latched for fleet 'lab': stop (seq 7) for r1, r2"
    )
    assert latched("lab", estop(8, False)) == "latched for fleet 'lab': go (seq 8) for every robot"


# --- hold() on a session of its own: no process, no network ---


@pytest.fixture
def local() -> Iterator[zenoh.Session]:
    """A Zenoh session that listens nowhere, connects nowhere and scouts nothing."""
    config: zenoh.Config = zenoh.Config()
    config.insert_json5("mode", json.dumps("peer"))
    config.insert_json5("listen/endpoints", "[]")
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    with zenoh.open(config) as session:
        yield session


SLOW = 1e-3  # Hz: no heartbeat within a test, so every latch heard is one put at once


def test_a_stop_is_latched_and_put_at_once(
    local: zenoh.Session, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="lab.live.latch")
    with Recorder(local, keys.ALL_LATCHES) as heard, hold(local, rate=SLOW) as holder:
        assert holder.holder == str(local.zid())
        local.put(keys.estop("a"), encode(estop(42, True, ["r2"])))
        wait_until(lambda: len(heard) >= 1, 5.0, "the latch put at once")
        (latch,) = heard.decoded(Latch)
        assert heard.samples()[0].key == keys.latch("a")
        assert heard.samples()[0].encoding.startswith("application/msgpack")
        assert (latch.fleet, latch.seq, latch.holder, latch.stops) == (
            "a",
            1,
            str(local.zid()),
            [estop(42, True, ["r2"])],
        )
        local.put(keys.estop("a"), encode(estop(41, False, ["r2"])))  # older: no change, no put
        local.put(keys.estop("a"), encode(estop(43, False)))
        wait_until(lambda: len(heard) >= 2, 5.0, "the go put at once")
        assert [(m.seq, [e.seq for e in m.stops]) for m in heard.decoded(Latch)] == [
            (1, [42]),
            (2, [43]),
        ]
    assert "latched for fleet 'a': stop (seq 42) for r2" in caplog.messages
    assert "latched for fleet 'a': go (seq 43) for every robot" in caplog.messages
    assert not any("seq 41" in m for m in caplog.messages)


def test_what_is_not_an_estop_put_is_not_latched(
    local: zenoh.Session, caplog: pytest.LogCaptureFixture
) -> None:
    with hold(local, rate=SLOW) as holder:
        local.delete(keys.estop("a"))  # a delete is no message: not even a bad one
        local.put(keys.estop("b"), b"\xc1")  # the positive control: a bad one is counted
        wait_until(lambda: holder.inbox.dropped >= 1, 5.0, "the bad e-stop counted")
        local.put("elsewhere/estop", encode(estop(1, True)))  # not a fleet's key
        local.put(keys.estop("c"), encode(estop(1, True)))
        wait_until(lambda: "c" in holder.fleets(), 5.0, "fleet c latched")
        assert (holder.inbox.dropped, holder.fleets()) == (1, ["c"])
    (warning,) = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert (warning.name, keys.estop("b") in warning.getMessage()) == ("lab.live.latch", True)


def test_a_fleet_is_learnt_from_its_guards_token_and_its_empty_latch_put(
    local: zenoh.Session,
) -> None:
    with Recorder(local, keys.ALL_LATCHES) as heard, hold(local, rate=SLOW) as holder:
        with local.liveliness().declare_token(keys.guard("a", "r1")):
            wait_until(lambda: len(heard) >= 1, 5.0, "fleet a's empty latch")
            assert holder.fleets() == ["a"]
            assert [(m.fleet, m.stops, m.seq) for m in heard.decoded(Latch)] == [("a", [], 1)]
        local.put(keys.estop("b"), encode(estop(1, True)))  # after the token's removal
        wait_until(lambda: len(heard) >= 2, 5.0, "fleet b's latch")
        assert [m.fleet for m in heard.decoded(Latch)] == ["a", "b"]  # no put for the delete


def test_a_token_already_there_is_learnt_when_the_holder_starts(local: zenoh.Session) -> None:
    with (
        local.liveliness().declare_token(keys.guard("a", "r1")),
        hold(local, rate=SLOW) as holder,
    ):
        wait_until(lambda: holder.fleets() == ["a"], 5.0, "fleet a learnt from history")


def test_the_holder_answers_each_fleet_asked_for_without_counting_a_beat(
    local: zenoh.Session,
) -> None:
    decoder = msgspec.msgpack.Decoder(Latch)
    with hold(local, rate=SLOW) as holder:
        holder.on_estop("a", estop(5, True))
        holder.on_estop("b", estop(6, False))
        one = list(local.get(keys.latch("a"), timeout=2.0))
        every = list(local.get(keys.ALL_LATCHES, timeout=2.0))
    answers = [decoder.decode(r.ok.payload.to_bytes()) for r in one if r.ok is not None]
    assert [(a.fleet, [e.seq for e in a.stops], a.seq) for a in answers] == [("a", [5], 0)]
    first = one[0].ok
    assert first is not None
    assert str(first.key_expr) == keys.latch("a")
    assert str(first.encoding).startswith("application/msgpack")
    fleets = sorted(decoder.decode(r.ok.payload.to_bytes()).fleet for r in every if r.ok)
    assert fleets == ["a", "b"]


WINDOW = 10 / 50.0  # s, ten periods of the 50 Hz holder below


def test_the_holder_beats_every_known_fleet_at_its_rate_until_the_block_ends(
    local: zenoh.Session,
) -> None:
    others = {t for t in threading.enumerate() if t.name == "latch"}  # the test router's
    with Recorder(local, keys.ALL_LATCHES) as heard:
        with hold(local, rate=50.0) as holder:
            (mine,) = [t for t in threading.enumerate() if t.name == "latch" and t not in others]
            assert mine.daemon  # it never keeps a process from ending
            holder.learn("a")
            holder.learn("b")
            start = time.monotonic()
            wait_until(lambda: len(heard) >= 20, 5.0, "ten beats of each fleet")
            took = time.monotonic() - start
            beats = heard.decoded(Latch)
            assert {m.fleet for m in beats} == {"a", "b"}
            seqs = [m.seq for m in beats]
            assert seqs == sorted(seqs)
            assert len(set(seqs)) == len(seqs)
            # the positive control: a window of WINDOW s catches a beat while it beats
            now = len(heard)
            wait_until(lambda: len(heard) > now, WINDOW, "a beat within the window")
        stopped = len(heard)
        assert not mine.is_alive()  # its thread ended with the block
        holder.learn("c")
        never_within(lambda: len(heard) > stopped, WINDOW, "a beat after the block ended")
    assert took >= 9 / 50.0, took  # not faster than its rate: 10 periods for 10 beats each


def test_the_default_rate_is_the_latch_rate(local: zenoh.Session) -> None:
    with Recorder(local, keys.latch("a")) as heard, hold(local) as holder:
        holder.learn("a")
        start = time.monotonic()
        wait_until(lambda: len(heard) >= 3, 5.0, "three beats")
        took = time.monotonic() - start
    assert 2 / LATCH_RATE <= took < 10 / LATCH_RATE, took

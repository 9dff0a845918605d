"""fleet up's watchdog (lab.live.watchdog) with real sockets: each child its own
NOTIFY_SOCKET; silent for the period after READY=1 is overdue, named once; a restart waits for
READY=1 again; STOPPING=1 and a child not yet ready are never overdue. The clock is the test's."""

from __future__ import annotations

import os
import stat
from collections.abc import Iterator
from pathlib import Path

import pytest

from fleet.node import sdnotify
from fleet.node.sdnotify import Notifier, from_env
from lab.live.watchdog import Watchdog

_MADE: list[Notifier] = []


@pytest.fixture
def dog() -> Iterator[Watchdog]:
    with Watchdog(1.0) as watchdog:
        yield watchdog
    while _MADE:
        _MADE.pop().close()


def child(dog: Watchdog, name: str) -> Notifier:
    """A notifier as child ``name`` makes it from the environment the watchdog gives it."""
    made = from_env(dog.env(name), pid=1)
    _MADE.append(made)
    return made


def test_each_child_gets_a_private_socket_of_its_own_and_the_period(dog: Watchdog) -> None:
    a, b = dog.env("guard r1"), dog.env("guard r2")
    assert a[sdnotify.WATCHDOG_USEC] == b[sdnotify.WATCHDOG_USEC] == "1000000"
    assert a[sdnotify.NOTIFY_SOCKET] != b[sdnotify.NOTIFY_SOCKET]
    assert dog.env("guard r1") == a  # asked again: the same
    folder = Path(a[sdnotify.NOTIFY_SOCKET]).parent
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    with from_env(a, pid=1) as n:
        assert n.interval == pytest.approx(0.5)


def test_a_ready_child_that_goes_silent_is_overdue_once(dog: Watchdog) -> None:
    n = child(dog, "guard r1")
    assert dog.poll(0.0) == []
    n.ready()
    assert dog.poll(0.0) == []
    assert dog.is_ready("guard r1")
    for t in (0.5, 1.0, 1.5, 2.0):  # keep-alives every 0.5 s: never overdue
        n.keepalive(t)
        assert dog.poll(t) == []
    assert dog.keepalives("guard r1") == 4
    assert dog.poll(2.9) == []  # 0.9 s of silence
    assert dog.poll(3.01) == ["guard r1"]
    assert dog.poll(5.0) == []  # said once, until it is started again


def test_a_child_not_ready_yet_or_stopping_is_never_overdue(dog: Watchdog) -> None:
    starting = child(dog, "guard r1")
    stopping = child(dog, "guard r2")
    stopping.ready()
    assert dog.poll(0.0) == []
    stopping.stopping()
    assert dog.poll(0.1) == []
    assert starting.enabled
    assert dog.poll(100.0) == []


def test_a_restart_forgets_the_last_run_and_waits_for_ready(dog: Watchdog) -> None:
    old = child(dog, "guard r1")
    old.ready()
    assert dog.poll(0.0) == []
    assert dog.poll(1.5) == ["guard r1"]
    old.send(sdnotify.WATCHDOG)  # the old run's last words, read after the restart: forgotten
    dog.started("guard r1")
    assert not dog.is_ready("guard r1")
    assert dog.poll(10.0) == []
    new = child(dog, "guard r1")
    new.ready()
    assert dog.poll(10.0) == []
    assert dog.poll(11.2) == ["guard r1"]


def test_a_first_start_makes_the_childs_socket(dog: Watchdog) -> None:
    dog.started("guard r1")  # as fleet up's Child.start: before it asks for the environment
    n = child(dog, "guard r1")
    n.ready()
    assert dog.poll(0.0) == []
    assert dog.is_ready("guard r1")


def test_children_are_watched_apart(dog: Watchdog) -> None:
    r1, r2 = child(dog, "guard r1"), child(dog, "guard r2")
    r1.ready()
    r2.ready()
    assert dog.poll(0.0) == []
    r2.send(sdnotify.WATCHDOG)
    assert dog.poll(0.8) == []
    assert dog.poll(1.2) == ["guard r1"]
    assert dog.silence("guard r2", 1.2) == pytest.approx(0.4)


def test_the_folder_goes_with_the_watchdog() -> None:
    with Watchdog(0.5) as watchdog:
        where = Path(watchdog.env("x")[sdnotify.NOTIFY_SOCKET])
        assert where.exists()
    assert not where.parent.exists()
    with pytest.raises(ValueError, match="period"):
        Watchdog(0.0)
    assert os.path.isabs(str(where))

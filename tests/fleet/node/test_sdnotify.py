"""The systemd notify protocol (fleet.node.sdnotify) against real AF_UNIX datagram sockets: a
path and an abstract ``@name``; the watchdog's interval; a no-op without the variables; each bad
value refused with one line naming the variable."""

from __future__ import annotations

import logging
import os
import socket
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from fleet.node import sdnotify
from fleet.node.sdnotify import Notifier, address, from_env, watchdog_interval


@pytest.fixture
def listener(tmp_path: Path) -> Iterator[tuple[str, socket.socket]]:
    """A datagram socket bound at a path: (the NOTIFY_SOCKET value, the socket)."""
    path = tmp_path / "notify.sock"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind(str(path))
        sock.settimeout(2.0)
        yield str(path), sock


def received(sock: socket.socket) -> list[bytes]:
    """Every datagram waiting on ``sock``."""
    got = []
    sock.setblocking(False)
    try:
        while True:
            got.append(sock.recv(4096))
    except BlockingIOError:
        return got
    finally:
        sock.settimeout(2.0)


def test_without_notify_socket_every_call_is_a_no_op() -> None:
    n = from_env({}, pid=1)  # no socket: nothing to close
    assert not n.enabled
    assert n.interval is None
    assert (n.ready(), n.keepalive(0.0), n.stopping()) == (False, False, False)
    assert n.sent == 0
    # A watchdog without a socket to tell is no watchdog either.
    assert from_env({sdnotify.WATCHDOG_USEC: "1000000"}, pid=1).interval is None


def test_ready_watchdog_and_stopping_reach_a_path_socket(
    listener: tuple[str, socket.socket],
) -> None:
    where, sock = listener
    with from_env({sdnotify.NOTIFY_SOCKET: where}, pid=1) as n:
        assert (n.enabled, n.interval) == (True, None)
        assert [n.ready(), n.send(sdnotify.WATCHDOG), n.stopping()] == [True] * 3
        assert [sock.recv(4096) for _ in range(3)] == [b"READY=1", b"WATCHDOG=1", b"STOPPING=1"]
        assert n.sent == 3


def test_an_abstract_name_is_a_nul_byte_then_the_name() -> None:
    name = f"fleet-test-{uuid.uuid4().hex}"
    assert address(f"@{name}") == b"\0" + name.encode()
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind(b"\0" + name.encode())
        sock.settimeout(2.0)
        with from_env({sdnotify.NOTIFY_SOCKET: f"@{name}"}, pid=1) as n:
            assert n.ready()
        assert sock.recv(4096) == b"READY=1"


def test_the_interval_is_half_the_watchdog_and_keepalives_keep_to_it(
    listener: tuple[str, socket.socket],
) -> None:
    where, sock = listener
    env = {sdnotify.NOTIFY_SOCKET: where, sdnotify.WATCHDOG_USEC: "1000000"}
    with from_env(env, pid=7) as n:
        assert n.interval == pytest.approx(0.5)
        sent = [n.keepalive(t) for t in (10.0, 10.1, 10.49, 10.5, 10.9, 11.0)]
    assert sent == [True, False, False, True, False, True]
    assert received(sock) == [b"WATCHDOG=1"] * 3


def test_a_watchdog_meant_for_another_pid_is_not_this_ones() -> None:
    env = {sdnotify.WATCHDOG_USEC: "2000000", sdnotify.WATCHDOG_PID: "42"}
    assert watchdog_interval(env, pid=42) == pytest.approx(1.0)
    assert watchdog_interval(env, pid=43) is None
    assert watchdog_interval({}, pid=43) is None
    assert watchdog_interval({sdnotify.WATCHDOG_USEC: "300000"}, pid=1) == pytest.approx(0.15)


@pytest.mark.parametrize(
    ("env", "named"),
    [
        ({sdnotify.NOTIFY_SOCKET: "run/notify"}, sdnotify.NOTIFY_SOCKET),
        ({sdnotify.NOTIFY_SOCKET: "@"}, sdnotify.NOTIFY_SOCKET),
        ({sdnotify.NOTIFY_SOCKET: "/x", sdnotify.WATCHDOG_USEC: "1s"}, sdnotify.WATCHDOG_USEC),
        ({sdnotify.NOTIFY_SOCKET: "/x", sdnotify.WATCHDOG_USEC: "0"}, sdnotify.WATCHDOG_USEC),
        ({sdnotify.NOTIFY_SOCKET: "/x", sdnotify.WATCHDOG_USEC: "-5"}, sdnotify.WATCHDOG_USEC),
        (
            {sdnotify.NOTIFY_SOCKET: "/x", sdnotify.WATCHDOG_USEC: "9", sdnotify.WATCHDOG_PID: "p"},
            sdnotify.WATCHDOG_PID,
        ),
    ],
)
def test_a_bad_value_is_refused_naming_its_variable(env: dict[str, str], named: str) -> None:
    with pytest.raises(ValueError, match=named) as err:
        from_env(env, pid=1)
    assert "\n" not in str(err.value)


def test_a_supervisor_that_went_away_is_said_once_and_never_raises(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    gone = tmp_path / "gone.sock"
    with Notifier(str(gone), interval=0.01) as n, caplog.at_level(logging.WARNING):
        assert not n.ready()
        assert not n.keepalive(0.0)
        assert not n.keepalive(1.0)
    said = [r for r in caplog.records if "cannot send" in r.getMessage()]
    assert len(said) == 1
    assert str(gone) in said[0].getMessage()
    assert n.sent == 0


def test_the_process_pid_is_the_default(listener: tuple[str, socket.socket]) -> None:
    where, _ = listener
    env = {
        sdnotify.NOTIFY_SOCKET: where,
        sdnotify.WATCHDOG_USEC: "100000",
        sdnotify.WATCHDOG_PID: str(os.getpid()),
    }
    with from_env(env) as n:
        assert n.interval == pytest.approx(0.05)

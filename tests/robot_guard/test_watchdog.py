"""robot-guard's keep-alives come from its own clock loop (alone and hosted): while the loop
turns, WATCHDOG=1 at the watchdog's interval and each GuardState's ``clock`` is fresh; when the
loop is stuck (here: the guard's lock held, so its tick cannot run), the keep-alives stop,
though nothing else in the process did."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from fleet.node.loop import StopFlag
from fleet.node.sdnotify import Notifier
from robot_guard.guard import Guard
from robot_guard.loop import clock_loop
from robot_guard.node import LoopClock, Node

INTERVAL = 0.02  # s between keep-alives (a watchdog of 40 ms)


@pytest.fixture
def listener(tmp_path: Path) -> Iterator[tuple[str, socket.socket]]:
    path = tmp_path / "notify.sock"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
        sock.bind(str(path))
        yield str(path), sock


def keepalives(sock: socket.socket, during: float) -> int:
    """WATCHDOG=1 datagrams that arrive on ``sock`` within ``during`` s."""
    count = 0
    deadline = time.monotonic() + during
    while (left := deadline - time.monotonic()) > 0.0:
        sock.settimeout(left)
        try:
            count += sock.recv(64) == b"WATCHDOG=1"
        except TimeoutError:
            break
    return count


def node(robot: str) -> Node:
    guard = Guard(robot, rate=50.0, start=time.monotonic())
    return Node(guard, lambda v, w, f, s: None, lambda state: None)


def _loop(nodes: list[Node], stop: StopFlag) -> None:
    clock_loop(nodes, nodes[0].wake, stop)


# alone: a host of one (robot-guard's one path, the --robot r1 on a robot's computer)
@pytest.mark.parametrize("count", [1, 3], ids=["alone", "hosted"])
def test_the_keepalive_is_the_clock_loops_and_stops_with_it(
    listener: tuple[str, socket.socket],
    count: int,
) -> None:
    where, sock = listener
    nodes = [node(f"r{k + 1}") for k in range(count)]
    with Notifier(where, INTERVAL) as notifier:
        clock = LoopClock(notifier)
        for n in nodes:
            n.clock = clock
            n.wake = nodes[0].wake  # a host's guards share one wake event
        stop = StopFlag(install=False)
        runner = threading.Thread(target=_loop, args=(nodes, stop), daemon=True)
        runner.start()
        try:
            assert keepalives(sock, 0.3) >= 5  # 15 due at 20 ms
            for n in nodes:
                assert abs(n.state().clock - time.time()) < 0.2
            stuck = nodes[-1]
            with stuck.lock:  # the loop blocks in this guard's tick
                keepalives(sock, 0.1)  # one already on its way
                assert keepalives(sock, 0.3) == 0
                assert runner.is_alive()
            assert keepalives(sock, 0.3) >= 5  # it turns again
        finally:
            stop.set()
            runner.join(5.0)
    assert not runner.is_alive()

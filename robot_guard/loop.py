"""The guards' one clock loop (:func:`clock_loop`): it sleeps to the earliest deadline of any
hosted guard (timeouts, slots, heartbeats, the deadman, the state each second), or until an
event brings one forward, then ticks the guards whose deadline came. Each turn is the
:class:`robot_guard.node.LoopClock`'s: a loop that stops turning stops the keep-alives.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence

from fleet.node.loop import StopFlag
from robot_guard.node import Node

MAX_WAIT = 0.05  # s, longest the loop sleeps before it looks at the stop flag again
HORIZON = 1.0  # s, the longest a guard's plan looks ahead (its state goes out each second)


def clock_loop(nodes: Sequence[Node], wake: threading.Event, stop: StopFlag) -> None:
    """The guards' clocks: sleep to the earliest planned deadline of any (or an event that
    brings one forward), then tick and plan again only the guards whose deadline came.

    A guard's deadline moves later at each command it forwards (its heartbeat, its timeout),
    so a plan made earlier is a deadline that comes too soon, never too late: that guard is
    ticked (which does nothing yet) and planned again then. Planning every guard at every wake
    would cost N plans per wake, and the wakes come at about the command rate: N² work a
    period. An event that brings a deadline forward (:meth:`Node.handle` sets ``wake``) makes
    every guard plan again, as it is not known whose it was. Each turn is the guards' clock's
    (:class:`robot_guard.node.LoopClock`, shared: the first guard's)."""
    clock = nodes[0].clock
    due = [time.monotonic() + node.plan(HORIZON) for node in nodes]
    while not stop.is_set():
        clock.turn()
        wait = min(min(due) - time.monotonic(), MAX_WAIT)  # the stop flag: at least 20 Hz
        if wait > 0.0 and wake.wait(wait):
            wake.clear()
            due = [time.monotonic() + node.plan(HORIZON) for node in nodes]
            continue
        now = time.monotonic()
        for k, node in enumerate(nodes):
            if due[k] <= now:
                node.tick()
                due[k] = time.monotonic() + node.plan(HORIZON)

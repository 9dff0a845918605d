"""One guard between Zenoh's callback threads and the clock loop (:class:`Node`): one lock, each
event's output sent at once, its ``GuardState`` published on every change and each second, and
one line a second about clamped, refused or deadman-zeroed commands. :class:`LoopClock` is the
clock loop's pulse: each GuardState's ``clock`` and the watchdog's keep-alive (docs/runtime.md).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable

import msgspec

from fleet.node import sdnotify
from fleet.wire.messages import GuardState
from robot_guard.guard import Guard, ToBase

STATE_PERIOD = 1.0  # s between two GuardState publications when nothing changes
SAY_PERIOD = 1.0  # s, the least time between two lines about clamped or refused commands

log = logging.getLogger(__name__)

BaseSink = Callable[[float, float, int, float], None]
"""Sends (v, w, frame_seq, stamp) to the base."""


class LoopClock:
    """The clock loop's pulse, set by the loop at each turn (:meth:`turn`): ``wall``, the wall
    time of its last turn (every GuardState's ``clock``), and the watchdog's keep-alive
    (``notifier``, rate-limited to its interval). A loop that stops turning stops both."""

    def __init__(self, notifier: sdnotify.Notifier | None = None) -> None:
        self.wall = time.time()
        self._notifier = notifier

    def turn(self) -> None:
        self.wall = time.time()
        if self._notifier is not None:
            self._notifier.keepalive(time.monotonic())


class Node:
    """The guard between Zenoh's threads and the clock loop: one lock, outputs sent at once."""

    def __init__(
        self,
        guard: Guard,
        to_base: BaseSink,
        to_state: Callable[[GuardState], None],
        wake: threading.Event | None = None,
        promote: Callable[[], None] | None = None,
    ) -> None:
        self.guard = guard
        # Called first in each thread that runs the guard (fleet.node.realtime.Promoter:
        # --realtime): Zenoh's callback threads and the clock loop.
        self._promote = promote
        self._to_base = to_base
        self._to_state = to_state
        self.lock = threading.Lock()
        self.wake = wake if wake is not None else threading.Event()
        self._status = guard.status()
        self._state_at = -math.inf
        self.planned = -math.inf  # when the clock loop means to wake next (monotonic s)
        self._said = (0, 0, 0)  # clamped, refused, links lost, as last said
        self._said_at = -math.inf
        self.clock = LoopClock()  # its clock loop's (shared by a host's guards)

    def handle(self, event: Callable[[float], ToBase | None]) -> None:
        """Run one event of the guard now; send its output and, if it changed, the state."""
        if self._promote is not None:
            self._promote()
        with self.lock:
            now = time.monotonic()
            self._send(event(now), now)
            sooner = self.guard.wake_at() < self.planned
        if sooner:  # the event brought a deadline forward (a waiting slot): wake the loop
            self.wake.set()

    def state(self) -> GuardState:
        with self.lock:
            return self._stamped()

    def _stamped(self) -> GuardState:
        """The guard's state now, with its clock loop's last turn (the lock held)."""
        return msgspec.structs.replace(self.guard.state(time.time()), clock=self.clock.wall)

    def plan(self, longest: float) -> float:
        """How long the clock loop may sleep (at most ``longest`` s); from now until it wakes,
        an event that brings the guard's deadline forward wakes it (:meth:`handle`)."""
        with self.lock:
            now = time.monotonic()
            due = min(self.guard.wake_at(), self._state_at + STATE_PERIOD)
            wait = min(due - now, longest)
            self.planned = now + wait if wait > 0.0 else -math.inf
            return wait

    def tick(self) -> None:
        if self._promote is not None:
            self._promote()
        with self.lock:
            self.planned = -math.inf  # awake: the loop plans again after this
            now = time.monotonic()
            self._send(self.guard.tick(now), now)
            if now >= self._state_at + STATE_PERIOD:
                self._publish_state(now)

    def _send(self, out: ToBase | None, now: float) -> None:
        if out is not None:
            self._to_base(out.v, out.w, out.frame_seq, out.stamp)
        if self.guard.status() != self._status:
            self._publish_state(now)
        counts = (self.guard.clamped, self.guard.refused, self.guard.links_lost)
        if counts != self._said and now >= self._said_at + SAY_PERIOD:
            self._say(counts, now)

    def _say(self, counts: tuple[int, int, int], now: float) -> None:
        """One line about what changed in the last-line counts (at most once a second)."""
        g = self.guard
        clamped, refused, lost = (new - old for new, old in zip(counts, self._said, strict=True))
        if clamped:
            log.warning(
                f"{g.robot}: {clamped} commands clamped to v_max {g.v_max:g} m/s, "
                f"w_max {g.w_max:g} rad/s ({g.clamped} so far)"
            )
        if refused:
            log.warning(
                f"{g.robot}: {refused} commands refused: frame ahead of the newest heard "
                f"(seq {g.newest_frame}) ({g.refused} so far)"
            )
        if lost:
            log.warning(f"{g.robot}: {g.why}; base zeroed ({g.links_lost} links lost so far)")
        self._said, self._said_at = counts, now

    def _publish_state(self, now: float) -> None:
        self._status = self.guard.status()
        self._state_at = now
        self._to_state(self._stamped())

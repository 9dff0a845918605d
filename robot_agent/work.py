"""Who answers a frame, the agents' or the main loop's thread, and the main loop itself: the
one lock around a process's controllers and publishers (docs/runtime.md)."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence

from fleet.node.loop import LatestSlot, StopFlag, Ticker
from fleet.wire.messages import Frame
from robot_agent.controller import Controller

MAX_WAIT = 0.05  # s, longest the loop blocks before it looks at the stop flag again


class Work:
    """Who answers a frame, and the lock around the controllers and the publishers.

    The thread zenoh-python runs the frame subscriber's callback in answers the frame it has
    just decoded when no one else is working (:meth:`offer`): one thread wake less on the way
    from frame to command than handing it to the main loop (0.15-0.2 ms on the 2-core
    development VM, docs/runtime.md). When the main loop is working (a stale zero, or a frame
    it took), the frame waits in the slot for it, and a newer one replaces it. The main loop
    sends the stale zeros; ``stale_ticking`` says it is sending them at the frame rate (a frame
    answered ends that). The answer is every hosted agent's in turn, one agent's alone
    (:func:`robot_agent.host.host_answer`)."""

    def __init__(
        self,
        controllers: Sequence[Controller],
        slot: LatestSlot[Frame],
        stop: StopFlag,
        promote: Callable[[], None] | None = None,
    ) -> None:
        self.lock = threading.Lock()
        self.closed = False  # the final zero is out: no frame is answered after it
        self.stale_ticking = False
        self._controllers = list(controllers)
        self._slot = slot
        self._answer: Callable[[Frame, float], bool] | None = None
        self._min_gap = 0.5 * controllers[0].period  # s between two frames that come in step
        self._last_offer = -math.inf
        self._ticker: Ticker | None = None  # the main loop's, while the inputs are stale
        self._stop = stop
        self._failed: list[BaseException] = []  # an error in the callback's thread
        # Called first in each thread that answers (fleet.node.realtime.Promoter: --realtime)
        self._promote = promote

    def start(self, answer: Callable[[Frame, float], bool]) -> None:
        """Frames are answered from here on by ``answer(frame, now)``, with :attr:`lock` held
        (False: the frame was not newer than the last one)."""
        with self.lock:
            self._answer = answer

    def offer(self, frame: Frame) -> None:
        """From Zenoh's callback: answer ``frame`` now if it comes in step (see below) and no
        one else is working, else leave it in the slot for the main loop.

        In step: at least half a frame period after the one before, and within the stale
        window. Frames that come bunched are a backlog being delivered (the process was held
        off the CPU, or stopped and resumed): answered here one by one, each would get a
        command from old poses. Through the slot a newer one replaces each, and the main loop
        answers the newest, as it does after a stale window. An error here stops the process:
        it is kept for :meth:`raise_failure` and the stop flag set."""
        try:
            if self._promote is not None:
                self._promote()
            self._offer(frame)
        except Exception as err:  # handed to the main thread: the process ends with it
            self._failed.append(err)
            self._stop.set()

    def raise_failure(self) -> None:
        """Raise the error that stopped the callback's thread, if one did."""
        if self._failed:
            raise self._failed[0]

    def _offer(self, frame: Frame) -> None:
        now = time.monotonic()
        bunched = now - self._last_offer < self._min_gap
        self._last_offer = now
        stale = any(c.is_stale(now) for c in self._controllers)
        if bunched or stale or not self.lock.acquire(blocking=False):
            self._slot.put(frame)
            return
        try:
            if self.closed:
                return
            if self._answer is None:  # not started: the main loop takes it once it is
                self._slot.put(frame)
                return
            if self._slot.take(0.0) is not None:  # an older one waited: skipped for this one
                self._slot.overwritten += 1
            self._answer(frame, now)
        finally:
            self.lock.release()

    def run(self, turn: Callable[[Frame | None, bool, float], bool]) -> None:
        """The main loop, until stopped or closed: wait for a frame in the slot (live, until
        the first controller's stale window ends, ``MAX_WAIT`` at most; stale, one tick of the
        frame rate, so the first frame after a gap is answered at most one period late),
        answer it, then ``turn(frame or None, answered, now)``, with :attr:`lock` held, sends
        the stale zeros and says whether the inputs are stale, which starts the ticks (a frame
        answered, here or in the callback, ends them)."""
        if self._promote is not None:
            self._promote()
        lead = self._controllers[0]
        while not self._stop.is_set():
            if self._ticker is None:
                deadline = lead.stale_after - (time.monotonic() - lead.last_arrival)
                frame = self._slot.take(min(max(deadline, 0.0), MAX_WAIT))
            elif self._ticker.wait(self._stop):
                break
            else:
                frame = self._slot.take(0.0)
            with self.lock:
                if self.closed:
                    break
                now = time.monotonic()
                assert self._answer is not None, "Work.start first"
                handled = frame is not None and self._answer(frame, now)
                stale = turn(frame, handled, now)
                if handled:
                    self._ticker = None
                elif stale and self._ticker is None:
                    self._ticker = Ticker(lead.period)
                    self.stale_ticking = True
                if not self.stale_ticking:  # a frame answered in Zenoh's callback ended them
                    self._ticker = None

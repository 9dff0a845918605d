"""Small pieces every fleet process shares: stop on SIGINT/SIGTERM, a drift-free ticker, a
latest-value slot between a Zenoh callback and the main loop, and one-line logging."""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from types import FrameType
from typing import Generic, TypeVar

T = TypeVar("T")


def say(name: str, message: str) -> None:
    """One line on stderr, prefixed with the process name."""
    print(f"[{name}] {message}", file=sys.stderr, flush=True)


class StopFlag:
    """Set by SIGINT or SIGTERM (both handled like Ctrl-C), or by ``set()``; idempotent.

    The signal handler takes no lock: it only writes a byte to a pipe, and a watcher thread
    sets the event. (Setting a ``threading.Event`` from the handler deadlocks when the signal
    lands while the main thread holds that event's own lock inside ``wait``.)
    """

    def __init__(self, install: bool = True) -> None:
        self._event = threading.Event()
        if install:
            read_fd, self._wake_fd = os.pipe()
            os.set_blocking(self._wake_fd, False)
            threading.Thread(
                target=self._watch, args=(read_fd,), name="stop-flag", daemon=True
            ).start()
            signal.signal(signal.SIGINT, self._handle)
            signal.signal(signal.SIGTERM, self._handle)

    def _watch(self, read_fd: int) -> None:
        os.read(read_fd, 1)
        self._event.set()

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        with contextlib.suppress(BlockingIOError):  # a byte is already waiting
            os.write(self._wake_fd, b"\0")

    def set(self) -> None:
        self._event.set()

    def is_set(self) -> bool:
        return self._event.is_set()

    def wait(self, timeout: float) -> bool:
        """Sleep up to ``timeout`` s; True if stopped meanwhile."""
        return self._event.wait(max(timeout, 0.0))


class Ticker:
    """Deadlines every ``period`` s of wall time, without drift; late ticks are skipped."""

    def __init__(self, period: float) -> None:
        if not period > 0.0:
            raise ValueError(f"Ticker: period must be > 0, got {period}")
        self.period = period
        self._next = time.monotonic() + period

    def wait(self, stop: StopFlag) -> bool:
        """Sleep to the next deadline; True if ``stop`` was set meanwhile."""
        now = time.monotonic()
        if self._next < now:  # fell behind: skip the missed deadlines, never burst
            self._next += self.period * (1 + int((now - self._next) / self.period))
        stopped = stop.wait(self._next - now)
        self._next += self.period
        return stopped


class LatestSlot(Generic[T]):
    """Keeps only the newest item: a callback ``put``s, the main loop ``take``s.

    A slow consumer never works through a backlog; ``overwritten`` counts what it skipped.
    """

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: T | None = None
        self.overwritten = 0

    def put(self, item: T) -> None:
        with self._cond:
            if self._item is not None:
                self.overwritten += 1
            self._item = item
            self._cond.notify()

    def take(self, timeout: float) -> T | None:
        """The newest item, waiting up to ``timeout`` s; None if nothing came."""
        with self._cond:
            if self._item is None:
                self._cond.wait(max(timeout, 0.0))
            item, self._item = self._item, None
            return item

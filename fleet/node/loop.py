"""Small pieces every fleet process shares: stop on SIGINT/SIGTERM, a drift-free ticker, a
latest-value slot between a Zenoh callback and the main loop, and its log lines on stderr."""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
import threading
import time
from types import FrameType
from typing import Generic, TypeVar

T = TypeVar("T")


PACKAGES = ("fleet", "lab", "sim", "mocap_bridge", "robot_agent", "robot_guard", "__main__")
"""The loggers ``setup_logging`` shows: the fleet's own top-level packages, and ``__main__``
(the logger of a module run as ``python -m lab.bench.pingpong``)."""


class _StderrLines(logging.Handler):
    """Each record as one line on ``sys.stderr``, flushed: the stream of the moment, not the
    one at setup (pytest swaps it per test)."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            line = self.format(record)
            sys.stderr.write(line + "\n")
            sys.stderr.flush()
        except Exception:
            self.handleError(record)


def setup_logging(name: str, level: int = logging.INFO) -> None:
    """Show this process's log lines on stderr, each ``[name] message``.

    Each process's ``cli`` calls it once, before it logs; a second call replaces the first (a
    new name). Only the fleet's own loggers (:data:`PACKAGES`, each module's
    ``logging.getLogger(__name__)``) get the handler, at ``level``: a library's records go where
    they would go without it (qtm-rt's errors to its own NullHandler). The fleet's records
    still reach the root logger's handlers too, pytest's ``caplog`` among them.
    """
    handler = _StderrLines(level)
    handler.setFormatter(
        logging.Formatter("[%(process_name)s] %(message)s", defaults={"process_name": name})
    )
    for package in PACKAGES:
        logger = logging.getLogger(package)
        for old in [h for h in logger.handlers if isinstance(h, _StderrLines)]:
            logger.removeHandler(old)
        logger.addHandler(handler)
        logger.setLevel(level)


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

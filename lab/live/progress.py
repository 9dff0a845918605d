"""A progress line for long work: rewritten in place on a terminal, silent anywhere else."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """``update`` rewrites one status line at most every ``every`` s of wall time, and only
    when ``stream`` is a terminal (so logs and pipes stay clean); ``done`` erases it."""

    def __init__(self, stream: TextIO | None = None, every: float = 0.5) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = self.stream.isatty()
        self.every = every
        self._last = -float("inf")
        self._width = 0

    def update(self, text: str) -> None:
        now = time.monotonic()
        if not self.enabled or now - self._last < self.every:
            return
        self._last = now
        self.stream.write("\r" + text.ljust(self._width))
        self.stream.flush()
        self._width = len(text)

    def done(self) -> None:
        if self.enabled and self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()
            self._width = 0

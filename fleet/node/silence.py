"""The one warning of a process that hears nothing of its fleet: said once, :data:`AFTER` s after
start, naming the fleet, what it listened for and where it joined.

A wrong ``--fleet`` (or a fleet file whose ``name`` is not the one the others run), a router
that is not up or an endpoint that goes nowhere all look the same from inside a process: no
message ever comes. Without this line, a robot-agent started on the wrong fleet handled 0 frames
and said nothing. :class:`Silence` is pure (its clock is passed in); :meth:`Silence.started`
checks it once from a timer thread, so the process's own loops are untouched.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

from fleet.node import dryrun

if TYPE_CHECKING:
    import zenoh

AFTER = 5.0  # s after start with nothing heard before the warning
_SLACK = 0.05  # s the timer waits past it, so that its check is never a hair early


class Silence:
    """Whether a process heard its fleet since ``start``: :meth:`hear` from a callback (or a
    ``heard()`` predicate asked at the check), and :meth:`check` warns once on ``log`` when
    :data:`AFTER` s (or ``after``) passed with nothing.

    ``fleet`` is the fleet name, ``listening`` what was waited for (``"a frame on
    fleet/lab/mocap/frame"``), ``where`` how the session joined (e.g.
    :func:`fleet.node.dryrun.session`)."""

    def __init__(
        self,
        fleet: str,
        listening: str,
        where: str,
        *,
        log: logging.Logger,
        start: float,
        after: float | None = None,
        heard: Callable[[], bool] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.fleet = fleet
        self.listening = listening
        self.where = where
        self.after = AFTER if after is None else after
        self._log = log
        self._start = start
        self._heard_fn = heard
        self._clock = clock
        self._heard = False
        self.said = False

    def hear(self) -> None:
        """Something of the fleet came (cheap: called from Zenoh's callbacks)."""
        self._heard = True

    def heard(self) -> bool:
        if not self._heard and self._heard_fn is not None and self._heard_fn():
            self._heard = True
        return self._heard

    def line(self) -> str:
        return (
            f"fleet {self.fleet!r}: heard nothing for {self.after:g} s after start (waiting for "
            f"{self.listening}; {self.where}): is the fleet name right (--fleet, else the fleet "
            "file's name) and is its router up at that endpoint?"
        )

    def check(self, now: float | None = None) -> bool:
        """Warn now if :attr:`after` s passed since start with nothing heard and it was not
        said yet; True when it warned."""
        now = self._clock() if now is None else now
        if self.said or now - self._start < self.after or self.heard():
            return False
        self.said = True
        self._log.warning(self.line())
        return True

    @contextmanager
    def started(self) -> Iterator[Silence]:
        """Check once, :attr:`after` s after start, from a daemon timer; cancelled on exit."""
        delay = max(self.after - (self._clock() - self._start), 0.0) + _SLACK
        timer = threading.Timer(delay, self.check)
        timer.daemon = True
        timer.start()
        try:
            yield self
        finally:
            timer.cancel()


def from_now(
    fleet: str,
    listening: str,
    config: zenoh.Config,
    log: logging.Logger,
    heard: Callable[[], bool] | None = None,
) -> Silence:
    """A :class:`Silence` from now of a process whose session opens from ``config`` (where it
    joins: :func:`fleet.node.dryrun.session`)."""
    return Silence(
        fleet, listening, dryrun.session(config), log=log, start=time.monotonic(), heard=heard
    )

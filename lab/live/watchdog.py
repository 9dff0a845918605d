"""A systemd-style watchdog for the processes ``fleet up`` (and ``fleet bench faults``) start.

The details are in docs/reliability.md, "`lab/live/watchdog.py`".
"""

from __future__ import annotations

import contextlib
import logging
import math
import socket
import tempfile
from dataclasses import dataclass
from pathlib import Path

from fleet.node import sdnotify
from fleet.node.closing import Closing

log = logging.getLogger(__name__)

DEFAULT_PERIOD = 1.0  # s, as the guard's systemd unit (WatchdogSec=1)
_DATAGRAM = 4096  # bytes read at a time (a notify state is a few lines)


@dataclass
class _Watched:
    sock: socket.socket
    path: Path
    ready: bool = False
    last: float = -math.inf  # monotonic s a datagram was last read
    overdue: bool = False  # named by poll(): not again until started()
    keepalives: int = 0
    stopping: bool = False


class Watchdog(Closing):
    """Watches children by name (see the module doc); ``period``: s without a keep-alive
    before a ready child is overdue. A context manager that closes its sockets and folder."""

    def __init__(self, period: float = DEFAULT_PERIOD) -> None:
        if not (math.isfinite(period) and period > 0.0):
            raise ValueError(f"watchdog period must be finite and > 0 s, got {period}")
        self.period = period
        self._folder = tempfile.TemporaryDirectory(prefix="fleet-wd-")  # mode 0700
        self._watched: dict[str, _Watched] = {}

    def env(self, name: str) -> dict[str, str]:
        """The environment child ``name`` runs with: its own socket (made on the first call),
        and the period in µs."""
        watched = self._watched.get(name)
        if watched is None:
            path = Path(self._folder.name) / f"{len(self._watched)}.sock"
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            sock.bind(str(path))
            sock.setblocking(False)
            watched = self._watched[name] = _Watched(sock, path)
        return {
            sdnotify.NOTIFY_SOCKET: str(watched.path),
            sdnotify.WATCHDOG_USEC: str(round(self.period * 1e6)),
        }

    def started(self, name: str) -> None:
        """Child ``name`` is about to be (re)started (call it before the start): what its last
        run sent is forgotten, and its watchdog waits for the new run's ``READY=1``."""
        self.env(name)  # its socket, if it has none yet
        watched = self._watched[name]
        self._drain(watched, -math.inf)
        watched.ready = watched.overdue = watched.stopping = False
        watched.last = -math.inf

    def is_ready(self, name: str) -> bool:
        """Whether child ``name`` has said ``READY=1``, as of the last :meth:`poll`."""
        return self._watched[name].ready

    def keepalives(self, name: str) -> int:
        """``WATCHDOG=1`` datagrams read from ``name`` since it was last started."""
        return self._watched[name].keepalives

    def poll(self, now: float) -> list[str]:
        """Read what arrived (``now``: monotonic s), then the children newly overdue: ready,
        not stopping, and silent for more than ``period`` s."""
        overdue = []
        for name, watched in self._watched.items():
            self._drain(watched, now)
            watching = watched.ready and not watched.stopping and not watched.overdue
            if watching and now - watched.last > self.period:
                watched.overdue = True
                overdue.append(name)
        return overdue

    def silence(self, name: str, now: float) -> float:
        """s since child ``name`` last sent anything (inf before its first datagram)."""
        return now - self._watched[name].last

    def _drain(self, watched: _Watched, now: float) -> None:
        while True:
            try:
                data = watched.sock.recv(_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            lines = data.decode(errors="replace").splitlines()
            watched.last = now
            if sdnotify.READY in lines:
                watched.ready = True
            if sdnotify.WATCHDOG in lines:
                watched.keepalives += 1
            if sdnotify.STOPPING in lines:
                watched.stopping = True

    def close(self) -> None:
        for watched in self._watched.values():
            watched.sock.close()
        self._watched.clear()
        with contextlib.suppress(OSError):
            self._folder.cleanup()

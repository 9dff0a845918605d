"""The systemd notify protocol, on a plain socket: ``READY=1``, ``WATCHDOG=1``, ``STOPPING=1``.

The details are in docs/hardware.md, "`fleet/node/sdnotify.py`".
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Mapping

from fleet.node.closing import Closing

log = logging.getLogger(__name__)

NOTIFY_SOCKET = "NOTIFY_SOCKET"
WATCHDOG_USEC = "WATCHDOG_USEC"
WATCHDOG_PID = "WATCHDOG_PID"
READY = "READY=1"
WATCHDOG = "WATCHDOG=1"
STOPPING = "STOPPING=1"


def address(value: str) -> str | bytes:
    """The socket address of a ``NOTIFY_SOCKET`` value: an absolute path, or ``@name`` (the
    abstract namespace: a NUL byte, then the name). ValueError for anything else."""
    if value.startswith("@") and len(value) > 1:
        return b"\0" + value[1:].encode()
    if value.startswith("/"):
        return value
    raise ValueError(
        f"{NOTIFY_SOCKET} must be an absolute path or @name (an AF_UNIX socket), got {value!r}"
    )


def watchdog_interval(environ: Mapping[str, str], pid: int) -> float | None:
    """s between two ``WATCHDOG=1``: half of ``WATCHDOG_USEC``; None when the variable is
    absent, or ``WATCHDOG_PID`` names another process (the watchdog is not this one's).
    ValueError for a value that is not a positive integer."""
    raw = environ.get(WATCHDOG_USEC)
    if raw is None or raw == "":
        return None
    owner = environ.get(WATCHDOG_PID)
    if owner:
        if not owner.isdigit():
            raise ValueError(f"{WATCHDOG_PID} must be a process id, got {owner!r}")
        if int(owner) != pid:
            return None
    if not raw.isdigit() or int(raw) == 0:
        raise ValueError(f"{WATCHDOG_USEC} must be a positive integer (µs), got {raw!r}")
    return int(raw) / 2e6


class Notifier(Closing):
    """Sends notify states to ``socket_address`` (None: every call does nothing).

    ``interval``: s between two keep-alives (:meth:`keepalive`), or None without a watchdog.
    A send that fails (the supervisor gone) is logged once and never raises: the program it
    serves goes on."""

    def __init__(self, socket_address: str | bytes | None, interval: float | None = None) -> None:
        if interval is not None and not interval > 0.0:
            raise ValueError(f"Notifier: interval must be > 0 s, got {interval}")
        self.address = socket_address
        self.interval = interval if socket_address is not None else None
        self._sock: socket.socket | None = None
        if socket_address is not None:
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
        self._next = -float("inf")  # monotonic s of the next keep-alive due
        self._failed = False
        self.sent = 0  # datagrams sent

    @property
    def enabled(self) -> bool:
        """Whether anything is sent at all (a ``NOTIFY_SOCKET`` was given)."""
        return self._sock is not None

    def send(self, state: str) -> bool:
        """Send ``state`` (``KEY=VALUE`` lines); whether it went."""
        if self._sock is None or self.address is None:
            return False
        try:
            self._sock.sendto(state.encode(), self.address)
        except OSError as err:
            if not self._failed:
                log.warning(f"systemd notify: cannot send to {self.address!r}: {err}")
                self._failed = True
            return False
        self.sent += 1
        return True

    def ready(self) -> bool:
        """``READY=1``: started up (systemd then starts the watchdog's clock)."""
        return self.send(READY)

    def stopping(self) -> bool:
        """``STOPPING=1``: shutting down on purpose."""
        return self.send(STOPPING)

    def keepalive(self, now: float) -> bool:
        """``WATCHDOG=1`` if :attr:`interval` s passed since the last one (``now``: monotonic
        s); whether one was sent. Nothing without a watchdog."""
        if self.interval is None or now < self._next:
            return False
        self._next = now + self.interval
        return self.send(WATCHDOG)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def from_env(environ: Mapping[str, str] | None = None, pid: int | None = None) -> Notifier:
    """The notifier the environment asks for (``os.environ``, this process's pid by default):
    a no-op one without ``NOTIFY_SOCKET``. ValueError, naming the variable, for a bad value."""
    env = os.environ if environ is None else environ
    raw = env.get(NOTIFY_SOCKET)
    if not raw:
        return Notifier(None)
    where = address(raw)
    interval = watchdog_interval(env, os.getpid() if pid is None else pid)
    return Notifier(where, interval)

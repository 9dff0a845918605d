"""The processes a benchmark starts: each in its own process group, its output in a temp file,
ended by pid; a bounded wait on a condition; a router in this process, or a session to one just
started."""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from signal import SIGINT, SIGKILL
from typing import IO, Protocol, TypeVar

import zenoh

from fleet.node.closing import Closing
from fleet.node.zsession import QUICK, open_session, zenoh_config
from lab.live import latch

T = TypeVar("T")


class Started(Protocol):
    """What a started process gives back to who started it."""

    def output(self) -> str: ...


class Start(Protocol):
    """``start(*args, prefix=...)``: run ``python ARGS`` (behind ``prefix``, e.g. ``ip netns exec
    NS``), as :meth:`Children.start` and the tests' ``Processes.start`` do."""

    def __call__(self, *args: str, prefix: Sequence[str] = ()) -> Started: ...


def wait_until(condition: Callable[[], bool], timeout: float, what: str) -> None:
    """Poll ``condition`` every 5 ms; TimeoutError naming ``what`` after ``timeout`` s."""
    wait_for_value(lambda: True if condition() else None, timeout, what)


def wait_for_value(get: Callable[[], T | None], timeout: float, what: str) -> T:
    """Poll ``get`` every 5 ms until it gives something other than None, and return that;
    TimeoutError naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while (value := get()) is None:
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(0.005)
    return value


class Child:
    """``python ARGS`` in its own process group (pgid = pid), stdout and stderr in a temp file."""

    def __init__(
        self,
        args: Sequence[str],
        prefix: Sequence[str] = (),
        cwd: str | None = None,
        env: dict[str, str] | None = None,
    ) -> None:
        self.args = list(args)
        self._log: IO[bytes] = tempfile.TemporaryFile()  # noqa: SIM115 - closed by close()
        # A prefix such as ``ip netns exec NS`` execs into Python: the pid stays the child's.
        self.proc = subprocess.Popen(
            [*prefix, sys.executable, *args],
            cwd=cwd,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            env=None if env is None else {**os.environ, **env},
        )

    @property
    def pid(self) -> int:
        return self.proc.pid

    def output(self) -> str:
        self._log.seek(0)
        return self._log.read().decode(errors="replace")

    def signal(self, signum: int) -> None:
        """Signal the group, if the child still runs (not yet reaped: the pid is still its)."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signum)

    def stop(self, signum: int = SIGINT, timeout: float = 10.0) -> int:
        """Signal, wait up to ``timeout`` s, then SIGKILL; the exit status."""
        self.signal(signum)
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.signal(SIGKILL)
            return self.proc.wait(5.0)

    def close(self) -> None:
        self._log.close()


class Children(Closing):
    """Every process a benchmark started; a context manager that ends them, newest first."""

    def __init__(self) -> None:
        self.started: list[Child] = []

    def start(
        self, *args: str, prefix: Sequence[str] = (), env: dict[str, str] | None = None
    ) -> Child:
        """``python ARGS`` behind ``prefix``, with ``env`` added to this process's environment."""
        child = Child(args, prefix, env=env)
        self.started.append(child)
        return child

    def close(self) -> None:
        """SIGINT every child at once (so that their shutdowns overlap), then wait for each,
        newest first, and SIGKILL any still there after 10 s."""
        for child in reversed(self.started):
            child.signal(SIGINT)
        for child in reversed(self.started):
            child.stop()
            child.close()
        self.started.clear()


def open_when_up(config: zenoh.Config, timeout: float = 15.0) -> zenoh.Session:
    """A session to a router just started, tried every 0.1 s until it answers; the last error
    after ``timeout`` s."""
    return open_session(config, wait=timeout, pauses=QUICK)


@contextlib.contextmanager
def local_router() -> Iterator[tuple[str, zenoh.Session]]:
    """A Zenoh router in this process on a free loopback port, scouting off: its endpoint (for
    children's ``--connect``) and its session (to publish and subscribe from the benchmark); it
    holds the e-stop latch, as ``fleet router`` does (the guards' deadman)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    config = zenoh_config(mode="router", listen=[endpoint], multicast_scouting=False)
    with zenoh.open(config) as session, latch.hold(session):
        yield endpoint, session

"""Starting and finding the fleet's processes in tests: loopback only, by process id."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO

import zenoh

from fleet.bench.transport import free_port
from tests.conftest import wait_until

ROOT = Path(__file__).resolve().parents[2]

__all__ = [
    "ROOT",
    "Process",
    "Processes",
    "free_port",
    "open_when_up",
    "pids_with",
    "unique_fleet",
    "wait_for",
]
wait_for = wait_until


def unique_fleet(tag: str) -> str:
    return f"t-{tag}-{uuid.uuid4().hex[:8]}"


def open_when_up(config: zenoh.Config, timeout: float = 15.0) -> zenoh.Session:
    """A test's own Zenoh session, tried until the router it connects to (just started by the
    test) answers; the last error after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return zenoh.open(config)
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def pids_with(marker: str) -> list[int]:
    """Processes whose command line contains ``marker`` (a test's unique fleet name)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            state = (entry / "stat").read_text().split()[2]
        except OSError:
            continue
        if marker in cmdline and state != "Z":
            found.append(int(entry.name))
    return found


class Process:
    """A child in its own process group, output to a temp file, ended by pid."""

    def __init__(self, args: list[str], prefix: Sequence[str] = ()) -> None:
        self.args = args
        self._log: IO[bytes] = tempfile.TemporaryFile()  # noqa: SIM115 - closed by close()
        # A prefix such as ``ip netns exec NS`` execs into Python: the pid stays the child's.
        self.proc = subprocess.Popen(
            [*prefix, sys.executable, *args],
            cwd=ROOT,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )

    @property
    def pid(self) -> int:
        return self.proc.pid

    def output(self) -> str:
        self._log.seek(0)
        return self._log.read().decode(errors="replace")

    def signal(self, signum: int) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signum)

    def close(self) -> None:
        self._log.close()

    def stop(self, timeout: float = 10.0) -> int:
        self.signal(signal.SIGINT)
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.signal(signal.SIGKILL)
            return self.proc.wait(5.0)


class Processes:
    """Everything a test started; ``close`` ends what is left and returns their output."""

    def __init__(self) -> None:
        self.started: list[Process] = []

    def start(self, *args: str, prefix: Sequence[str] = ()) -> Process:
        p = Process(list(args), prefix)
        self.started.append(p)
        return p

    def close(self) -> str:
        logs = []
        for p in reversed(self.started):
            p.stop()
            logs.append(f"--- {' '.join(p.args)} (exit {p.proc.returncode})\n{p.output()}")
            p.close()
        return "\n".join(logs)

    def __iter__(self) -> Iterator[Process]:
        return iter(self.started)

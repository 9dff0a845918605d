"""Starting and finding the fleet's processes in tests: loopback only, ended by process id.

A :class:`Process` is started in its own process group. ``fleet up`` starts each of its children
in a new session of its own, so signalling the group of ``fleet up`` does not reach them, and
once ``fleet up`` is gone they are orphans nobody can find by their parent. So whenever a
process has to be killed (:meth:`Process.kill`, or :meth:`Process.stop` when SIGINT was not
enough), its descendants are collected first (:meth:`Process.tree`, by the parent links in
/proc while they are still there), and each is then killed by its process id.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
import uuid
from collections.abc import Iterator, Sequence
from pathlib import Path

import psutil  # type: ignore[import-untyped]  # pulled in by rerun-sdk; no stubs installed

from lab.bench.children import Child, open_when_up
from lab.bench.transport import free_port
from tests.conftest import wait_until

ROOT = Path(__file__).resolve().parents[2]

__all__ = [
    "ROOT",
    "Process",
    "Processes",
    "end_all",
    "ended",
    "free_port",
    "open_when_up",
    "pids_with",
    "unique_fleet",
    "wait_for",
]
wait_for = wait_until


def unique_fleet(tag: str) -> str:
    return f"t-{tag}-{uuid.uuid4().hex[:8]}"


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


def ended(p: psutil.Process) -> bool:
    """Whether ``p`` has ended: no longer running (psutil compares its start time, so a reused
    pid is not taken for it) or a zombie waiting to be reaped."""
    try:
        return not p.is_running() or p.status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


def end_all(tree: Sequence[psutil.Process], timeout: float = 5.0) -> list[psutil.Process]:
    """SIGKILL every process of ``tree`` that still runs, by pid (psutil checks that the pid is
    still that process), and wait up to ``timeout`` s for them to end; those still there."""
    for p in tree:
        if not ended(p):
            with contextlib.suppress(psutil.NoSuchProcess):
                p.kill()
    deadline = time.monotonic() + timeout
    left = [p for p in tree if not ended(p)]
    while left and time.monotonic() < deadline:
        time.sleep(0.02)
        left = [p for p in left if not ended(p)]
    return left


class Process(Child):
    """A child in its own process group, output to a temp file, ended by pid (with its
    descendants, if it has to be killed)."""

    def __init__(self, args: list[str], prefix: Sequence[str] = ()) -> None:
        super().__init__(args, prefix, cwd=str(ROOT))
        self._tree: dict[int, psutil.Process] = {}

    def tree(self) -> list[psutil.Process]:
        """The descendants of this process that still run: those it has now, and those seen at
        an earlier call (an orphan is still found after its parent is gone)."""
        if self.proc.poll() is None:  # not reaped: the pid is still this process
            with contextlib.suppress(psutil.NoSuchProcess):
                for child in psutil.Process(self.pid).children(recursive=True):
                    self._tree.setdefault(child.pid, child)
        return [p for p in self._tree.values() if not ended(p)]

    def kill(self) -> int:
        """SIGKILL this process's group and, by pid, every descendant (collected before the
        kill); its exit status."""
        tree = self.tree()
        self.signal(signal.SIGKILL)
        code = self.proc.wait(5.0)
        end_all(tree)
        return code

    def stop(self, signum: int = signal.SIGINT, timeout: float = 10.0) -> int:
        """Signal its group (SIGINT) and wait; if it is still there after ``timeout`` s,
        :meth:`kill`. Descendants still running after its exit are killed by pid too."""
        tree = self.tree()
        self.signal(signum)
        try:
            code = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return self.kill()
        end_all(tree)
        return code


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

"""Real-time priority (Linux ``SCHED_FIFO``) for the threads that answer frames.

The details are in docs/runtime.md, "`fleet/node/realtime.py`".
"""

from __future__ import annotations

import argparse
import os
import threading
from collections.abc import Callable

from fleet.node.argtypes import parsed

MIN_PRIORITY = 1
MAX_PRIORITY = 99  # sched_get_priority_max(SCHED_FIFO) on Linux
CAP_SYS_NICE = 23  # the capability's bit in /proc/self/status CapEff


def priority(text: str) -> int:
    """``--realtime``'s value: an integer from 1 to 99."""
    value = parsed(text, int, "an integer")
    if not MIN_PRIORITY <= value <= MAX_PRIORITY:
        raise argparse.ArgumentTypeError(
            f"a SCHED_FIFO priority is {MIN_PRIORITY} to {MAX_PRIORITY}, got {text}"
        )
    return value


def refusal(prio: int) -> str | None:
    """Why this process may not run threads at ``SCHED_FIFO`` priority ``prio``, in one line;
    None when it may."""
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_FIFO needs Linux"
    if os.geteuid() == 0 or _has_cap_sys_nice():
        return None
    import resource  # POSIX only, like sched_setscheduler

    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    if soft == resource.RLIM_INFINITY or soft >= prio:
        return None
    return (
        f"this process may not take SCHED_FIFO priority {prio}: its rtprio limit is {soft} "
        "(ulimit -r) and it has no CAP_SYS_NICE; raise the limit (systemd LimitRTPRIO=, "
        "limits.conf rtprio) or leave out --realtime"
    )


def refused(prio: int | None) -> str | None:
    """The one-line error for ``--realtime prio`` when this process may not have it (every
    command that takes the flag says this, exit 2, before any session); None when it may, or
    without the flag."""
    why = None if prio is None else refusal(prio)
    return None if why is None else f"--realtime {prio}: {why}"


def flags(prio: int | None) -> list[str]:
    """``--realtime prio`` for a child's command line, or nothing without."""
    return [] if prio is None else ["--realtime", str(prio)]


def _has_cap_sys_nice() -> bool:
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("CapEff:"):
                    return bool(int(line.split()[1], 16) >> CAP_SYS_NICE & 1)
    except OSError:
        pass
    return False


class Promoter:
    """Called in a thread, puts that thread at ``SCHED_FIFO`` ``prio`` the first time (each
    thread once; later calls cost a set lookup); with ``prio`` None it does nothing. A refusal
    by the kernel, which :func:`refusal` should have foreseen, is said once through ``warn``
    and the thread keeps its normal priority."""

    def __init__(self, prio: int | None, warn: Callable[[str], None]) -> None:
        self.prio = prio
        self.raised = 0  # threads raised
        self._warn = warn
        self._seen: set[int] = set()
        self._warned = False
        self._lock = threading.Lock()

    def __call__(self) -> None:
        if self.prio is None:
            return
        tid = threading.get_native_id()
        if tid in self._seen:
            return
        with self._lock:
            if tid in self._seen:
                return
            self._seen.add(tid)
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.prio))
            except (OSError, AttributeError) as err:
                if not self._warned:
                    self._warned = True
                    self._warn(
                        f"--realtime {self.prio}: SCHED_FIFO refused ({err}); this thread runs "
                        "at normal priority"
                    )
            else:
                self.raised += 1


def promoter(prio: int | None, warn: Callable[[str], None]) -> Promoter | None:
    """A :class:`Promoter` for ``prio``, or None without one (nothing to call per event)."""
    return None if prio is None else Promoter(prio, warn)


def clause(prio: int | None) -> str:
    """For the start and dry-run lines: ``, SCHED_FIFO priority 10``, or nothing without."""
    return "" if prio is None else f", SCHED_FIFO priority {prio}"


def add_realtime_arg(parser: argparse.ArgumentParser, what: str) -> None:
    """``--realtime PRIO`` on ``parser``; ``what`` names the threads it raises."""
    parser.add_argument(
        "--realtime",
        type=priority,
        default=None,
        metavar="PRIO",
        help=f"run {what} at SCHED_FIFO priority PRIO (1-99), ahead of every normal thread; "
        "needs root, CAP_SYS_NICE or an rtprio limit >= PRIO (systemd LimitRTPRIO=), else "
        "exit 2 (default: normal priority)",
    )

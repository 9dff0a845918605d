"""--realtime: the priority's range, who may have it, and the promoter in each thread."""

from __future__ import annotations

import argparse
import os
import threading

import pytest

from fleet.node import realtime
from tests.conftest import need_fifo


@pytest.mark.parametrize("text", ["0", "100", "-1", "ten", "1.5"])
def test_a_priority_out_of_1_to_99_is_refused(text: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError, match=r"priority is 1 to 99|integer"):
        realtime.priority(text)


@pytest.mark.parametrize("text", ["1", "10", "99"])
def test_a_priority_in_1_to_99_is_taken(text: str) -> None:
    assert realtime.priority(text) == int(text)


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="Linux only")
def test_without_root_or_cap_sys_nice_the_rtprio_limit_decides(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import resource

    monkeypatch.setattr(os, "geteuid", lambda: 1000)
    monkeypatch.setattr(realtime, "_has_cap_sys_nice", lambda: False)
    monkeypatch.setattr(resource, "getrlimit", lambda which: (0, 0))
    why = realtime.refusal(10)
    assert why is not None
    assert "rtprio limit is 0" in why
    assert "LimitRTPRIO" in why
    monkeypatch.setattr(resource, "getrlimit", lambda which: (20, 20))
    assert realtime.refusal(10) is None
    assert realtime.refusal(20) is None
    assert realtime.refusal(21) is not None
    monkeypatch.setattr(realtime, "_has_cap_sys_nice", lambda: True)
    assert realtime.refusal(99) is None


def test_the_capability_is_read_from_this_process_status() -> None:
    with open("/proc/self/status", encoding="ascii") as status:
        eff = next(int(line.split()[1], 16) for line in status if line.startswith("CapEff:"))
    assert realtime._has_cap_sys_nice() == bool(eff >> realtime.CAP_SYS_NICE & 1)


def _policy_in_thread(promote: realtime.Promoter, times: int = 1) -> tuple[int, int]:
    seen: list[tuple[int, int]] = []

    def body() -> None:
        for _ in range(times):
            promote()
        seen.append((os.sched_getscheduler(0), os.sched_getparam(0).sched_priority))

    thread = threading.Thread(target=body)
    thread.start()
    thread.join()
    return seen[0]


def test_the_promoter_raises_the_thread_it_is_called_in_and_no_other() -> None:
    need_fifo(7)
    warned: list[str] = []
    promote = realtime.Promoter(7, warned.append)
    assert _policy_in_thread(promote, times=3) == (os.SCHED_FIFO, 7)
    assert promote.raised == 1  # the same thread again costs a lookup, no second call
    assert os.sched_getscheduler(0) == os.SCHED_OTHER  # the calling test's thread untouched
    assert warned == []


def test_without_a_priority_the_promoter_leaves_threads_as_they_are() -> None:
    promote = realtime.Promoter(None, lambda line: None)
    assert _policy_in_thread(promote) == (os.SCHED_OTHER, 0)
    assert promote.raised == 0


def test_a_refusal_by_the_kernel_is_said_once_and_the_thread_runs_on(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def refuse(pid: int, policy: int, param: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    warned: list[str] = []
    promote = realtime.Promoter(7, warned.append)
    assert _policy_in_thread(promote) == (os.SCHED_OTHER, 0)
    assert _policy_in_thread(promote) == (os.SCHED_OTHER, 0)
    assert len(warned) == 1
    assert "--realtime 7: SCHED_FIFO refused" in warned[0]
    assert promote.raised == 0


def test_the_refusal_line_and_the_child_flags() -> None:
    assert realtime.refused(None) is None
    assert realtime.flags(None) == []
    assert realtime.flags(10) == ["--realtime", "10"]


def test_a_fifo_test_skips_here_but_fails_under_ci_where_it_must_run(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(realtime, "refusal", lambda prio: f"no {prio} here")
    assert realtime.refused(3) == "--realtime 3: no 3 here"
    monkeypatch.delenv("FLEET_REQUIRE_NETNS", raising=False)
    with pytest.raises(pytest.skip.Exception, match="no 3 here"):
        need_fifo(3)
    monkeypatch.setenv("FLEET_REQUIRE_NETNS", "1")
    with pytest.raises(pytest.fail.Exception, match="FLEET_REQUIRE_NETNS is set and no 3 here"):
        need_fifo(3)

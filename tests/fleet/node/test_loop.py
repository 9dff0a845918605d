"""fleet.node.loop: the stop flag under signals, the ticker, the latest-value slot, the
log lines."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time

import pytest

from fleet.node import loop
from fleet.node.loop import PACKAGES, LatestSlot, StopFlag, Ticker
from scripts.import_graph import PACKAGES as PROJECT

# The main thread spends nearly all its time inside StopFlag.wait, which is where a handler
# that takes the event's lock would deadlock.
_BUSY_WAITER = """
from fleet.node.loop import StopFlag
stop = StopFlag()
print("ready", flush=True)
while not stop.wait(0.0):
    pass
print("stopped", flush=True)
"""


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_wait_always_stops(signum: int) -> None:
    for _ in range(5):
        with subprocess.Popen(
            [sys.executable, "-c", _BUSY_WAITER], stdout=subprocess.PIPE, text=True
        ) as proc:
            try:
                assert proc.stdout is not None
                assert proc.stdout.readline().strip() == "ready"
                time.sleep(0.05)
                proc.send_signal(signum)
                assert proc.wait(5.0) == 0
                assert proc.stdout.read().strip() == "stopped"
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait(5.0)


def test_set_from_another_thread_wakes_a_waiter() -> None:
    stop = StopFlag(install=False)
    assert not stop.is_set()
    assert not stop.wait(0.0)
    threading.Timer(0.05, stop.set).start()
    assert stop.wait(5.0)
    assert stop.is_set()
    stop.set()  # idempotent
    assert stop.wait(0.0)


def test_ticker_rejects_a_bad_period() -> None:
    with pytest.raises(ValueError, match="period must be > 0"):
        Ticker(0.0)


class _Clock:
    """A monotonic clock the test moves, and a stop flag whose waits move it by what they sleep:
    the ticker's arithmetic without the machine's timing."""

    def __init__(self) -> None:
        self.now = 100.0
        self.slept: list[float] = []

    def monotonic(self) -> float:
        return self.now

    def wait(self, timeout: float) -> bool:
        self.slept.append(timeout)
        self.now += max(timeout, 0.0)
        return False

    def stop_flag(self) -> StopFlag:
        """A StopFlag, never set, whose ``wait`` sleeps on this clock."""
        stop = StopFlag(install=False)
        stop.wait = self.wait  # type: ignore[method-assign]
        return stop


@pytest.fixture
def clock(monkeypatch: pytest.MonkeyPatch) -> _Clock:
    fake = _Clock()
    monkeypatch.setattr(loop, "time", fake)  # the module's own name only, not time itself
    return fake


def test_ticker_sleeps_to_each_deadline_without_drift(clock: _Clock) -> None:
    stop = clock.stop_flag()
    ticker = Ticker(0.01)
    clock.now += 0.004  # work done between ticks
    ticker.wait(stop)
    clock.now += 0.007
    ticker.wait(stop)
    assert clock.slept == pytest.approx([0.006, 0.003])
    assert clock.now == pytest.approx(100.02)  # on the grid of the start, not drifting


def test_ticker_skips_missed_deadlines_instead_of_bursting(clock: _Clock) -> None:
    stop = clock.stop_flag()
    ticker = Ticker(0.01)
    clock.now += 0.1 + 0.003  # ten periods late, and a bit
    ticker.wait(stop)
    ticker.wait(stop)
    # a burst would return at once (sleep <= 0) ten times; skipping sleeps to the next
    # deadline on the grid, then a whole period
    assert clock.slept == pytest.approx([0.007, 0.01])
    assert clock.now == pytest.approx(100.12)


def test_ticker_returns_true_when_stopped() -> None:
    stop = StopFlag(install=False)
    stop.set()
    assert Ticker(10.0).wait(stop)


def test_latest_slot_keeps_only_the_newest() -> None:
    slot: LatestSlot[int] = LatestSlot()
    assert slot.take(0.0) is None
    for i in range(3):
        slot.put(i)
    assert slot.take(0.0) == 2
    assert slot.overwritten == 2
    assert slot.take(0.0) is None


_LOGS = """
import logging
from fleet.node.loop import setup_logging
logging.getLogger("lab.live.up").info("before setup: not shown")
setup_logging("fleet-sim")
logging.getLogger("sim.process").info("running %r at x%g", "pair", 4.0)
logging.getLogger("mocap_bridge.process").warning("100 % of it, %s")  # no args: no formatting
logging.getLogger("fleet.wire").debug("below INFO: not shown")
logging.getLogger("a_library").error("a library's record, as without setup_logging")
logging.getLogger("__main__").info("a module run with python -m")
setup_logging("robot-agent r1")  # renamed, not doubled
logging.getLogger("robot_agent.process").error("two\\nlines")
"""


def test_setup_logging_gives_todays_prefixed_lines_on_stderr() -> None:
    run = subprocess.run(
        [sys.executable, "-c", _LOGS], capture_output=True, text=True, timeout=30, check=True
    )
    assert run.stdout == ""
    assert run.stderr == (
        "[fleet-sim] running 'pair' at x4\n"
        "[fleet-sim] 100 % of it, %s\n"
        "a library's record, as without setup_logging\n"  # logging's last resort, unprefixed
        "[fleet-sim] a module run with python -m\n"
        "[robot-agent r1] two\nlines\n"
    )


def test_every_package_of_the_project_has_its_log_lines_shown() -> None:
    """A package left out of PACKAGES logs into nothing (``fleet up``'s own lines went silent
    when the apps moved to lab/)."""
    assert set(PROJECT) <= set(PACKAGES)

"""A hung guard (``kill -STOP``), live on loopback:

- ``fleet status`` shows it ``HUNG`` within a second (its token outlives the frozen process by
  the Zenoh lease, 10 s, during which it showed ``up armed``), and ``up`` again once resumed;
- under ``fleet up``, the watchdog kills it by pid once its clock loop has sent no keep-alive for
  the period, says so, and with ``--restart on-failure`` starts it again at once: its base gets
  a zero from the new guard, which is disarmed until ``fleet go``.
"""

from __future__ import annotations

import signal
import threading
import time
from pathlib import Path

import msgspec
import zenoh

from fleet.node.zsession import child_args, zenoh_config
from fleet.wire import keys
from fleet.wire.messages import Command
from lab.live.status import CLEAR
from lab.live.up import WATCHDOG_PERIOD
from tests.conftest import ROOT, Spawn, wait_until
from tests.live.procs import Processes, unique_fleet
from tests.live.test_estop import states
from tests.live.test_status import rows
from tests.live.test_up_failures import BOUND, _one, _up

PAIR = ROOT / "deploy" / "scenarios" / "pair.toml"
START = 40.0  # s for processes to come up on a loaded 2-core machine
WITHIN = 1.0  # s from the freeze to a screen that says HUNG (the bound)


def _screen(output: str) -> str:
    """The newest whole screen of ``fleet status --watch`` (the last before the last clear)."""
    screens = output.split(CLEAR)
    return screens[-2] if len(screens) > 2 else ""


def _guard_column(screen: str, robot: str) -> str | None:
    row = rows(screen).get(robot)
    return None if row is None else row[1][1:].split()[2]


def test_fleet_status_shows_a_stopped_guard_hung_within_a_second(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str
) -> None:
    common = child_args(router, fleet_name)
    guard = spawn(["-m", "robot_guard", str(PAIR), "--robot", "r1", *common])
    spawn(["-m", "robot_guard", str(PAIR), "--robot", "r2", *common])
    wait_until(lambda: len(states(bus, fleet_name)) == 2, START, "both guards")
    watch = spawn(
        [
            "-m",
            "fleet",
            "status",
            "--watch",
            "--interval",
            "0.1",
            "--connect",
            router,
            "--fleet",
            fleet_name,
        ]
    )
    wait_until(lambda: _guard_column(_screen(watch.output()), "r1") == "up", START, "r1 up")
    try:
        guard.signal_group(signal.SIGSTOP)
        frozen = time.monotonic()
        wait_until(lambda: _guard_column(_screen(watch.output()), "r1") == "HUNG", 5.0, "r1 HUNG")
        took = time.monotonic() - frozen
        screen = _screen(watch.output())
        assert took <= WITHIN, f"HUNG after {took:.2f} s\n{screen}"
        assert _guard_column(screen, "r2") == "up", screen
        assert "guard hung: no answer for" in rows(screen)["r1"][1], screen
        # A one-shot status started while it is frozen says so too, and exits 1.
        once = spawn(
            ["-m", "fleet", "status", "--wait", "1", "--connect", router, "--fleet", fleet_name,
             "--mode", "client", "--no-multicast-scouting"]
        )  # fmt: skip
        assert once.wait(60.0) == 1, once.output()
        assert _guard_column(once.output(), "r1") == "HUNG", once.output()
    finally:
        guard.signal_group(signal.SIGCONT)
    wait_until(lambda: _guard_column(_screen(watch.output()), "r1") == "up", 10.0, "r1 up again")


def test_fleet_ups_watchdog_kills_a_hung_guard_and_its_restart_zeroes_the_base(
    procs: Processes, tmp_path: Path
) -> None:
    fleet = unique_fleet("hung")
    up, endpoint = _up(procs, tmp_path, fleet, "--restart", "on-failure")
    heard: list[tuple[float, float, float]] = []  # (arrival monotonic, v, w) on r2's base
    lock = threading.Lock()
    decoder = msgspec.msgpack.Decoder(Command)

    def on_base(sample: zenoh.Sample) -> None:
        cmd = decoder.decode(sample.payload.to_bytes())
        with lock:
            heard.append((time.monotonic(), cmd.v, cmd.w))

    def since(t: float) -> list[tuple[float, float, float]]:
        with lock:
            return [h for h in heard if h[0] >= t]

    config = zenoh_config(mode="client", connect=[endpoint], multicast_scouting=False)
    with zenoh.open(config) as session, session.declare_subscriber(keys.base(fleet, "r2"), on_base):
        t = time.monotonic()
        wait_until(lambda: any(v or w for _, v, w in since(t)), BOUND, "r2's base to drive")
        hung = _one(up, "robot_guard", robot="r2")
        hung.suspend()  # SIGSTOP, by its pid
        frozen = time.monotonic()
        wait_until(lambda: "guard r2 hung" in up.output(), BOUND, "fleet up to say r2 hung")
        wait_until(
            lambda: any(v == w == 0.0 for _, v, w in since(frozen)), BOUND, "a zero on r2's base"
        )
        zero_after = next(h[0] for h in since(frozen) if h[1] == h[2] == 0.0) - frozen
        assert not hung.is_running()  # killed, by its pid
        restarted = _one(up, "robot_guard", robot="r2")
        assert restarted.pid != hung.pid
        # Killed a period after its last keep-alive, which came at most half a period before
        # the hang (WATCHDOG_USEC / 2): never sooner than that.
        assert WATCHDOG_PERIOD / 2 <= zero_after <= WATCHDOG_PERIOD + 10.0, zero_after
        t = time.monotonic()
        wait_until(lambda: len(since(t)) >= 5, BOUND, "the new guard's heartbeats")
        assert all(v == w == 0.0 for _, v, w in since(t))  # disarmed until fleet go
    out = up.output()
    assert f"guard r2 hung: no watchdog keep-alive for {WATCHDOG_PERIOD:g} s" in out
    assert "restarted guard r2 after its hang: it is disarmed until fleet go" in out
    assert "guard r1 hung" not in out  # the others were never taken for hung

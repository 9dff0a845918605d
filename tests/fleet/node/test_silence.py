"""A process that hears nothing of its fleet for 5 s says so once, naming the fleet and where it
joined: the rule on an injected clock, then wired into a real agent, guard and bridge (their
``main`` in this process, on an isolated session, with the wait made short)."""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import zenoh

from fleet.config.loader import load_team
from fleet.node import silence as silence_module
from fleet.node.loop import StopFlag
from fleet.node.silence import AFTER, Silence
from lab.bench.transport import free_port
from mocap_bridge import process as bridge
from robot_agent import host as agent
from robot_guard import host as guard
from tests.conftest import wait_until

ROOT = Path(__file__).resolve().parents[3]
PAIR = ROOT / "deploy" / "scenarios" / "pair.toml"
LOG = logging.getLogger("test.silence")


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def _warnings(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]


def test_nothing_heard_for_5_s_is_said_once_naming_the_fleet_and_the_endpoint(
    caplog: pytest.LogCaptureFixture,
) -> None:
    clock = Clock()
    watch = Silence(
        "lab",
        "a frame on fleet/lab/mocap/frame",
        "client of tcp/10.0.0.1:7447",
        log=LOG,
        start=clock(),
        clock=clock,
    )
    assert AFTER == 5.0
    clock.now += 4.9
    assert not watch.check()
    clock.now += 0.1
    assert watch.check()
    clock.now += 60.0
    assert not watch.check()  # once
    assert _warnings(caplog) == [
        "fleet 'lab': heard nothing for 5 s after start (waiting for a frame on "
        "fleet/lab/mocap/frame; client of tcp/10.0.0.1:7447): is the fleet name right (--fleet, "
        "else the fleet file's name) and is its router up at that endpoint?"
    ]


@pytest.mark.parametrize("how", ["hear", "predicate"])
def test_a_process_that_heard_its_fleet_says_nothing(
    how: str, caplog: pytest.LogCaptureFixture
) -> None:
    clock = Clock()
    heard = [False]
    watch = Silence(
        "lab",
        "x",
        "y",
        log=LOG,
        start=clock(),
        clock=clock,
        heard=(lambda: heard[0]) if how == "predicate" else None,
    )
    clock.now += 1.0
    if how == "hear":
        watch.hear()
    else:
        heard[0] = True
    clock.now += 10.0
    assert not watch.check()
    assert _warnings(caplog) == []


# -- wired into the processes ---------------------------------------------------------------


def _isolated() -> zenoh.Config:
    """A peer alone on a loopback port of its own: it hears nobody."""
    config: zenoh.Config = zenoh.Config()
    config.insert_json5("mode", json.dumps("peer"))
    config.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{free_port()}"]))
    config.insert_json5("scouting/multicast/enabled", "false")
    return config


@contextmanager
def _running(run: Callable[[StopFlag], object]) -> Iterator[None]:
    stop = StopFlag(install=False)
    thread = threading.Thread(target=run, args=(stop,), daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(30.0)
        assert not thread.is_alive()


def _said(caplog: pytest.LogCaptureFixture, fleet: str, waited: str) -> Callable[[], bool]:
    def said() -> bool:
        return any(
            w.startswith(f"fleet {fleet!r}: heard nothing for 0.3 s")
            and waited in w
            and "peer listening on tcp/127.0.0.1:" in w  # where it joined
            for w in _warnings(caplog)
        )

    return said


def test_an_agent_guard_and_bridge_that_hear_nothing_say_so(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture, fleet_name: str
) -> None:
    monkeypatch.setattr(silence_module, "AFTER", 0.3)
    caplog.set_level(logging.INFO)
    team = load_team(PAIR)

    def run_agent(stop: StopFlag) -> None:
        agent.host_main(team, ["r1"], _isolated(), fleet=fleet_name, stop=stop)

    def run_guard(stop: StopFlag) -> None:
        guard.host_main(
            team, [("r2", None)], _isolated(), fleet=fleet_name, rate=team.rate, stop=stop
        )

    def run_bridge(stop: StopFlag) -> None:
        bridge.main(_isolated(), fleet_name, team=list(team.ids), stop=stop)

    with _running(run_agent), _running(run_guard), _running(run_bridge):
        for waited in (
            f"a frame on fleet/{fleet_name}/mocap/frame",
            f"its agent (fleet/{fleet_name}/robots/r2/alive)",
            f"an agent's token on fleet/{fleet_name}/robots/*/alive",
        ):
            wait_until(_said(caplog, fleet_name, waited), 20.0, f"the line: {waited}")

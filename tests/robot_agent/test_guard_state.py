"""robot-agent follows its guard's state: not armed, each frame gets a zero with status
"estopped" (and the PID starts over); armed again, it drives. It asks for the state at start."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
import zenoh

from fleet.wire import keys
from fleet.wire.messages import ENCODING, GuardState, Telemetry, encode
from tests.conftest import Spawn
from tests.robot_agent.helpers import Run, make_frame
from tests.robot_agent.test_process import LATE, ROBOT, Agent


def _state(armed: bool, why: str) -> GuardState:
    return GuardState(
        robot=ROBOT, armed=armed, why=why, zero="" if armed else "estopped", sent=time.time()
    )


@pytest.fixture
def held_agent(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str
) -> Iterator[tuple[Agent, zenoh.Session, str]]:
    """An agent started while a (fake) guard answers queries with "e-stopped" and, as a real
    guard does each second, publishes that state until the test takes over the key."""
    key = keys.guard(fleet_name, ROBOT)
    held = encode(_state(False, "hands off"))

    def on_query(query: zenoh.Query) -> None:
        query.reply(key, held, encoding=zenoh.Encoding(ENCODING))

    with bus.declare_queryable(key, on_query):
        agent = Agent(spawn, router, bus, fleet_name)
        agent.wait_alive()
        # The agent's query at start may run before the route to this queryable exists; the
        # guard's own publication then tells it (a real guard's comes each second).
        bus.put(key, held, encoding=zenoh.Encoding(ENCODING))
        yield agent, bus, key
        agent.close()


def _until(agent: Agent, run: Run, seq: int, status: str) -> tuple[int, Telemetry]:
    """Send frames from ``seq`` on until one is answered with ``status`` (bounded): the state
    published meanwhile takes its own way to the agent. The next seq and that answer."""
    for k in range(seq, seq + 50):
        agent.send(make_frame(run, LATE + k, seq=k))
        report = agent.report_for(k)
        if report.status == status:
            return k + 1, report
    raise AssertionError(f"no frame answered with status {status!r} in 50")


def test_a_guard_that_holds_the_robot_gets_estopped_zeros_then_the_agent_drives_on_go(
    held_agent: tuple[Agent, zenoh.Session, str], run: Run
) -> None:
    agent, bus, key = held_agent
    # The state came from the query at start, or from the guard's publication.
    _, held = _until(agent, run, 1, "estopped")
    assert (held.status, held.v, held.w) == ("estopped", 0.0, 0.0)
    assert "hands off" in held.reason
    assert (agent.command_for(held.frame_seq).v, agent.command_for(held.frame_seq).w) == (0.0, 0.0)
    assert held.pid_i == (0.0, 0.0)
    bus.put(key, encode(_state(True, "go")), encoding=zenoh.Encoding(ENCODING))
    seq, driving = _until(agent, run, held.frame_seq + 1, "ok")
    assert driving.v != 0.0
    bus.put(key, encode(_state(False, "stop again")), encoding=zenoh.Encoding(ENCODING))
    seq, again = _until(agent, run, seq, "estopped")
    assert (again.v, again.w) == (0.0, 0.0)
    assert "stop again" in again.reason
    assert agent.command_for(again.frame_seq).v == 0.0

"""robot-agent over real Zenoh: a router in the test process, the agent as a child process."""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Iterator, Sequence
from types import TracebackType
from typing import TYPE_CHECKING

import msgspec
import pytest
import zenoh

from fleet.config.bind import team_step
from fleet.control.agent import first_frame_slots
from fleet.control.pid import PidState
from fleet.node import realtime
from fleet.node.zsession import child_args
from fleet.wire import keys
from fleet.wire.messages import ENCODING, Command, Frame, Telemetry, encode
from robot_agent.process import cli
from tests.conftest import Recorder, Spawn, Spawned, need_fifo, thread_policies, wait_until
from tests.robot_agent.helpers import SCENARIO, Run, make_frame, robot_rows, target_rows

if TYPE_CHECKING:
    from typing_extensions import Self  # typing.Self from Python 3.11

ROBOT = "r1"
LATE = 400  # a frame of the lockstep run with unsaturated commands
# Bounds for hanging, not requirements (the times themselves: fleet bench timing's agent).
START = 60.0  # s, bound on the agent's start-up (imports, Zenoh session)
WAIT = 30.0  # s, bound on anything else


class Alive:
    """Whether a liveliness token is declared, as a liveliness subscriber sees it."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self._lock = threading.Lock()
        self._alive = False
        self._resources = contextlib.ExitStack()
        self._resources.enter_context(
            session.liveliness().declare_subscriber(key, self._on, history=True)
        )

    def _on(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self._alive = sample.kind == zenoh.SampleKind.PUT

    def __bool__(self) -> bool:
        with self._lock:
            return self._alive

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._resources.close()


class Agent:
    """One robot-agent child, what it publishes, and a publisher of frames to it."""

    def __init__(
        self,
        spawn: Spawn,
        router: str,
        bus: zenoh.Session,
        fleet: str,
        extra: Sequence[str] = (),
    ) -> None:
        self._resources = contextlib.ExitStack()
        enter = self._resources.enter_context
        self.alive = enter(Alive(bus, keys.alive(fleet, ROBOT)))
        self.cmds = enter(Recorder(bus, keys.cmd(fleet, ROBOT)))
        self.telemetry = enter(Recorder(bus, keys.telemetry(fleet, ROBOT)))
        self.frames = enter(
            bus.declare_publisher(keys.frame(fleet), encoding=zenoh.Encoding(ENCODING))
        )
        self.proc: Spawned = spawn(
            [
                "-m",
                "robot_agent",
                str(SCENARIO),
                "--robot",
                ROBOT,
                *child_args(router, fleet),
                *extra,
            ]
        )

    def wait_alive(self) -> None:
        wait_until(lambda: bool(self.alive), START, "the agent's liveliness token")

    def send(self, frame: Frame) -> None:
        self.frames.put(encode(frame))

    def send_raw(self, payload: bytes) -> None:
        self.frames.put(payload)

    def commands(self) -> list[Command]:
        return self.cmds.decoded(Command)

    def reports(self) -> list[Telemetry]:
        return self.telemetry.decoded(Telemetry)

    def report_for(self, frame_seq: int) -> Telemetry:
        """The telemetry of ``frame_seq``, waiting for it."""
        wait_until(
            lambda: any(t.frame_seq == frame_seq for t in self.reports()),
            WAIT,
            f"telemetry for frame {frame_seq}",
        )
        return next(t for t in self.reports() if t.frame_seq == frame_seq)

    def command_for(self, frame_seq: int) -> Command:
        wait_until(
            lambda: any(c.frame_seq == frame_seq for c in self.commands()),
            WAIT,
            f"a command for frame {frame_seq}",
        )
        return next(c for c in self.commands() if c.frame_seq == frame_seq)

    def close(self) -> None:
        self._resources.close()


@pytest.fixture
def agent(spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str) -> Iterator[Agent]:
    """A started robot-agent for r1 of paper-test1 (its liveliness token not yet awaited)."""
    started = Agent(spawn, router, bus, fleet_name)
    yield started
    started.close()


@pytest.mark.parametrize("hosted", [[], ["--robot", "r2"]], ids=["alone", "hosted"])
def test_realtime_raises_the_threads_that_answer_frames_and_no_other(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, run: Run, hosted: list[str]
) -> None:
    need_fifo(5)
    agent = Agent(spawn, router, bus, fleet_name, ["--realtime", "5", *hosted])
    try:
        agent.wait_alive()
        for seq in (1000, 1001):
            agent.send(make_frame(run, LATE + seq - 1000, seq=seq))
            agent.command_for(seq)
        threads = thread_policies(agent.proc.pid)
        raised = {tid for tid, policy in threads.items() if policy == (os.SCHED_FIFO, 5)}
        assert agent.proc.pid in raised  # the main loop
        assert len(raised) >= 2  # and the thread Zenoh runs the frame's callback in
        assert any(policy == (os.SCHED_OTHER, 0) for policy in threads.values())  # Zenoh's own
        assert "SCHED_FIFO priority 5" in agent.proc.output()
    finally:
        agent.close()


def test_the_liveliness_token_lives_until_sigint(agent: Agent) -> None:
    agent.wait_alive()
    assert agent.proc.stop(signal.SIGINT, timeout=WAIT) == 0
    wait_until(lambda: not agent.alive, WAIT, "the token to go")
    assert "stopped:" in agent.proc.output()


def test_the_liveliness_token_goes_when_the_agent_is_killed(agent: Agent) -> None:
    agent.wait_alive()
    assert agent.proc.stop(signal.SIGKILL, timeout=WAIT) == -signal.SIGKILL
    wait_until(lambda: not agent.alive, WAIT, "the token to go")


def test_a_frame_gives_the_command_of_the_pure_step(agent: Agent, run: Run) -> None:
    agent.wait_alive()
    frame = make_frame(run, LATE, seq=1000)
    agent.send(frame)
    command = agent.command_for(1000)
    robots, targets = robot_rows(run, LATE), target_rows(run, LATE)
    slots = first_frame_slots(run.team.control.order, robots, targets)  # its first frame
    expected, _ = team_step(run.team, 0, slots)(PidState(), frame.stamp, robots, targets)
    assert (command.v, command.w) == (expected.v, expected.w)
    assert command.v != 0.0
    assert command.stamp == frame.stamp
    report = agent.report_for(1000)
    assert report.status == "ok"
    assert (report.seq, report.a_rot, report.s) == (command.seq, expected.a_rot, expected.s)
    assert report.compute_us > 0.0
    assert {s.encoding for s in agent.cmds.samples()} == {ENCODING}


def test_malformed_frames_are_dropped_and_counted(agent: Agent, run: Run) -> None:
    agent.wait_alive()
    agent.send_raw(b"\xc1 not msgpack")
    agent.send_raw(msgspec.msgpack.encode({"seq": "one", "stamp": 0.0, "bodies": []}))
    nan_body = {"id": "r1", "kind": "robot", "x": float("nan"), "y": 0.0, "valid": True}
    agent.send_raw(msgspec.msgpack.encode({"seq": 5, "stamp": 0.0, "bodies": [nan_body]}))
    agent.send_raw(encode(Command(seq=0, stamp=0.0, frame_seq=0, v=0.1, w=0.0)))
    agent.send(make_frame(run, LATE, seq=7))
    report = agent.report_for(7)
    assert (report.status, report.dropped) == ("ok", 4)
    assert not any(t.frame_seq == 5 for t in agent.reports())
    assert agent.proc.poll() is None
    logged = agent.proc.output().count("dropped malformed message")
    assert 1 <= logged < 4  # at most once per key per second


def test_without_frames_it_keeps_sending_zero_commands_then_resumes(agent: Agent, run: Run) -> None:
    agent.wait_alive()
    wait_until(lambda: len(agent.cmds) >= 25, WAIT, "25 commands without frames")
    reports = agent.reports()
    assert {t.status for t in reports} == {"stale"}
    commands = agent.commands()
    assert all((c.v, c.w, c.frame_seq) == (0.0, 0.0, -1) for c in commands)
    # every one published, none lost or repeated; how often (one frame period) is what
    # fleet bench timing prints as the agent's stale_period_ms
    seqs = [c.seq for c in commands]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    agent.send(make_frame(run, LATE, seq=1))
    assert agent.report_for(1).status == "ok"
    assert agent.command_for(1).v != 0.0
    done = len(agent.cmds)
    wait_until(
        lambda: any(t.status == "stale" for t in agent.reports()[done:]),
        WAIT,
        "stale again after the frame",
    )


def test_an_invalid_own_robot_gives_zeros_with_status_invalid(agent: Agent, run: Run) -> None:
    agent.wait_alive()
    agent.send(make_frame(run, LATE, seq=3, invalid={ROBOT}))
    report = agent.report_for(3)
    assert report.status == "invalid"
    assert ROBOT in report.reason
    command = agent.command_for(3)
    assert (command.v, command.w) == (0.0, 0.0)


def test_sigint_sends_one_final_zero_command(agent: Agent, run: Run) -> None:
    agent.wait_alive()
    agent.send(make_frame(run, LATE, seq=9))
    assert agent.command_for(9).v != 0.0
    assert agent.proc.stop(signal.SIGINT, timeout=WAIT) == 0
    wait_until(
        lambda: any(t.status == "stopped" for t in agent.reports()), WAIT, "the stopped report"
    )
    last_cmd, last_report = agent.commands()[-1], agent.reports()[-1]
    assert (last_cmd.v, last_cmd.w, last_cmd.frame_seq) == (0.0, 0.0, -1)
    assert (last_report.status, last_report.seq) == ("stopped", last_cmd.seq)
    assert [t.status for t in agent.reports()].count("stopped") == 1
    out = agent.proc.output()
    assert "1 frames handled" in out


def test_sigterm_stops_it_like_sigint(agent: Agent) -> None:
    agent.wait_alive()
    assert agent.proc.stop(signal.SIGTERM, timeout=WAIT) == 0
    wait_until(lambda: not agent.alive, WAIT, "the token to go")
    wait_until(
        lambda: any(t.status == "stopped" for t in agent.reports()), WAIT, "the stopped report"
    )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ([str(SCENARIO), "--robot", "r9"], "no robot 'r9' (robots: r1, r2, r3, r4, r5)"),
        (["missing.toml", "--robot", "r1"], "missing.toml: cannot read file"),
        ([str(SCENARIO), "--robot", "r1", "--set", "control.d=-1"], "control.d: must be > 0"),
    ],
)
def test_a_bad_file_or_robot_is_one_line_and_exit_2(
    args: list[str], message: str, caplog: pytest.LogCaptureFixture
) -> None:
    assert cli(args) == 2
    said = "\n".join(caplog.messages) + "\n"
    assert message in said
    assert said.count("\n") == 1


@pytest.mark.parametrize("robots", [["r1"], ["r1", "r2"]], ids=["alone", "hosted"])
def test_realtime_that_may_not_be_had_is_one_line_and_exit_2_before_any_session(
    robots: list[str], monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    monkeypatch.setattr(realtime, "refusal", lambda prio: f"no priority {prio} for you")
    opened: list[object] = []
    monkeypatch.setattr(zenoh, "open", lambda config: opened.append(config))
    flags = [flag for rid in robots for flag in ("--robot", rid)]
    assert cli([str(SCENARIO), *flags, "--realtime", "10"]) == 2
    said = "\n".join(caplog.messages) + "\n"
    assert said == "--realtime 10: no priority 10 for you\n"
    assert opened == []

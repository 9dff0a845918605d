"""Who answers a frame: Zenoh's callback thread when it comes in step, else the main loop."""

from __future__ import annotations

import threading
import time
from typing import Any, cast

import msgspec
import pytest
import zenoh

from fleet.control.occlusion import DROP_AFTER
from fleet.node.loop import LatestSlot, StopFlag
from fleet.wire.messages import Command, Frame, Inbox, Telemetry
from robot_agent.controller import Controller, Output
from robot_agent.host import Hosted, host_answer, hosted_agents
from robot_agent.work import Work
from tests.robot_agent.helpers import Run, make_frame


class _Commands:
    """A command publisher's stand-in: each command put, decoded (a telemetry one: ``None``)."""

    def __init__(self, commands: list[Command] | None) -> None:
        self.commands = commands

    def put(self, payload: bytes) -> None:
        if self.commands is not None:
            self.commands.append(msgspec.msgpack.decode(payload, type=Command))


def _started(controller: Controller, slot: LatestSlot[Frame], sent: list[Command]) -> Work:
    """A host of one, as ``robot-agent FILE --robot r1`` runs it: its commands into ``sent``."""
    agent = Hosted(controller, stamp_at_put=False)
    agent.attach(cast(zenoh.Publisher, _Commands(sent)), cast(zenoh.Publisher, _Commands(None)))
    work = Work([controller], slot, StopFlag(install=False))
    work.start(host_answer(work, [agent], Inbox(Frame)))
    return work


class _Agent:
    def __init__(self, run: Run) -> None:
        self.controller = Controller(run.team, "r1", start=time.monotonic())
        self.slot: LatestSlot[Frame] = LatestSlot()
        self.sent: list[Command] = []
        self.work = _started(self.controller, self.slot, self.sent)

    def seqs(self) -> list[int]:
        return [c.frame_seq for c in self.sent]


def test_a_frame_in_step_is_answered_in_the_callback(run: Run) -> None:
    agent = _Agent(run)
    agent.work.offer(make_frame(run, 0))
    assert agent.seqs() == [0]  # at once, in the caller's thread
    assert agent.slot.take(0.0) is None


def test_frames_that_come_bunched_wait_in_the_slot_and_the_newest_is_taken(run: Run) -> None:
    agent = _Agent(run)
    agent.work.offer(make_frame(run, 0))
    for k in (1, 2, 3):  # a backlog delivered at once: none is answered with old poses
        agent.work.offer(make_frame(run, k))
    assert agent.seqs() == [0]
    waiting = agent.slot.take(0.0)
    assert waiting is not None
    assert waiting.seq == 3
    assert agent.slot.overwritten == 2


def test_after_the_stale_window_the_frame_goes_to_the_main_loop(run: Run) -> None:
    agent = _Agent(run)
    agent.controller = Controller(run.team, "r1", start=time.monotonic() - 1.0)
    agent.work = _started(agent.controller, agent.slot, agent.sent)
    agent.work.offer(make_frame(run, 0))
    assert agent.sent == []
    assert agent.slot.take(0.0) is not None


def test_while_the_main_loop_works_the_frame_waits_for_it(run: Run) -> None:
    agent = _Agent(run)
    with agent.work.lock:
        agent.work.offer(make_frame(run, 0))
    assert agent.sent == []
    waiting = agent.slot.take(0.0)
    assert waiting is not None
    assert waiting.seq == 0


def test_after_the_final_zero_no_frame_is_answered(run: Run) -> None:
    agent = _Agent(run)
    agent.work.closed = True
    agent.work.offer(make_frame(run, 0))
    assert agent.sent == []


def test_a_frame_before_the_start_waits_for_the_main_loop(run: Run) -> None:
    controller = Controller(run.team, "r1", start=time.monotonic())
    slot: LatestSlot[Frame] = LatestSlot()
    work = Work([controller], slot, StopFlag(install=False))
    work.offer(make_frame(run, 0))  # the token is out, the publishers not yet given
    waiting = slot.take(0.0)
    assert waiting is not None
    assert waiting.seq == 0


class _Put:
    """A publisher's stand-in: what was put, in order, and each command's ``sent``."""

    def __init__(self, name: str, log: list[str], stamps: list[float] | None = None) -> None:
        self.name, self.log, self.stamps = name, log, stamps

    def put(self, payload: bytes) -> None:
        self.log.append(self.name)
        if self.stamps is not None:
            self.stamps.append(msgspec.msgpack.decode(payload, type=Command).sent)


def test_a_host_answers_a_frame_in_step_for_every_agent_commands_first(
    run: Run, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Every agent's step, then every command back to back, then every telemetry (one wake of
    Zenoh's sending thread for the commands, robot_agent.host.host_answer), at once."""
    start = time.monotonic()
    agents = [Hosted(Controller(run.team, r, start=start)) for r in ("r1", "r2", "r3")]
    puts: list[str] = []
    stamps: list[float] = []
    for agent in agents:
        step = agent.controller.on_frame

        def logged(*args: Any, _step: Any = step, _robot: str = agent.robot) -> Output:
            puts.append(f"{_robot}/step")
            return cast(Output, _step(*args))

        monkeypatch.setattr(agent.controller, "on_frame", logged)
        agent.attach(
            cast(zenoh.Publisher, _Put(f"{agent.robot}/cmd", puts, stamps)),
            cast(zenoh.Publisher, _Put(f"{agent.robot}/tel", puts)),
        )
    slot: LatestSlot[Frame] = LatestSlot()
    work = Work([a.controller for a in agents], slot, StopFlag(install=False))
    work.start(host_answer(work, agents, Inbox(Frame)))
    before = time.time()
    work.offer(make_frame(run, 0))
    assert puts == [  # at once, in the caller's thread
        *("r1/step", "r2/step", "r3/step"),
        *("r1/cmd", "r2/cmd", "r3/cmd"),
        *("r1/tel", "r2/tel", "r3/tel"),
    ]
    assert all(before <= sent <= time.time() for sent in stamps)  # each stamped at its put
    work.offer(make_frame(run, 1))  # bunched: left for the main loop
    assert len(puts) == 9
    waiting = slot.take(0.0)
    assert waiting is not None
    assert waiting.seq == 1


def test_each_thread_that_answers_calls_promote_first(run: Run) -> None:
    """--realtime: Zenoh's callback thread (offer) and the main loop (run) each call the
    promoter before they answer anything; other threads never do."""
    threads: list[int] = []
    controller = Controller(run.team, "r1", start=time.monotonic())
    slot: LatestSlot[Frame] = LatestSlot()
    stop = StopFlag(install=False)
    work = Work([controller], slot, stop, lambda: threads.append(threading.get_native_id()))
    agent = Hosted(controller, stamp_at_put=False)
    sent: list[Command] = []
    agent.attach(cast(zenoh.Publisher, _Commands(sent)), cast(zenoh.Publisher, _Commands(None)))
    work.start(host_answer(work, [agent], Inbox(Frame)))
    callback = threading.Thread(target=work.offer, args=(make_frame(run, 0),))
    callback.start()
    callback.join()
    assert [c.frame_seq for c in sent] == [0]
    assert threads == [callback.native_id]

    def main_loop() -> None:
        stop.set()  # one pass of the loop's set-up, no turn
        work.run(lambda frame, handled, now: False)

    loop = threading.Thread(target=main_loop)
    loop.start()
    loop.join()
    assert threads == [callback.native_id, loop.native_id]


class _Stamps:
    """A publisher's stand-in: the ``sent`` of each message put (of type ``kind``)."""

    def __init__(self, kind: type[Command] | type[Telemetry]) -> None:
        self.kind = kind
        self.sent: list[float] = []

    def put(self, payload: bytes) -> None:
        self.sent.append(msgspec.msgpack.decode(payload, type=self.kind).sent)


@pytest.mark.parametrize("robots", [["r1"], ["r1", "r2"]])
def test_alone_a_command_goes_with_its_steps_stamp_hosted_with_its_puts(
    run: Run, robots: list[str]
) -> None:
    """On the wire an agent alone is as it always was: its command's ``sent`` is the step's
    (its telemetry's); in a host of several each command is stamped at its put, after every
    agent's step (so later than its telemetry's)."""
    agents = hosted_agents(run.team, robots, 1.0, DROP_AFTER, threading.Lock())
    puts = [(_Stamps(Command), _Stamps(Telemetry)) for _ in agents]
    for agent, (cmd, tel) in zip(agents, puts, strict=True):
        agent.attach(cast(zenoh.Publisher, cmd), cast(zenoh.Publisher, tel))
    work = Work([a.controller for a in agents], LatestSlot(), StopFlag(install=False))
    work.start(host_answer(work, agents, Inbox(Frame)))
    work.offer(make_frame(run, 0))
    for cmd, tel in puts:
        assert len(cmd.sent) == len(tel.sent) == 1
        if len(robots) == 1:
            assert cmd.sent == tel.sent
        else:
            assert cmd.sent > tel.sent

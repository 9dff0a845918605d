"""Bad inputs to real robot-agents (and a real mocap-bridge) over Zenoh on loopback: crafted
frames, and what each agent does with them (docs/reliability.md, the input rows).

Each test starts the agents it needs (paper-test1, order = listed) and publishes frames of a
lockstep run on ``mocap/frame`` from the test router's session, paced at the scenario's 50 Hz
where the stream has to be live. Every command an agent sent is checked, bit for bit, against
the pure step (:func:`tests.agent_model.check_stream`), and each test checks the case's own
outcome: dropped and counted, zero with its status, the PID restarted (the first command after
the fault is a fresh agent's for the same frame), the process alive. With ``-s`` each test
prints its measured figures on lines that start with ``FIGURE``.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import signal
import time
from collections.abc import Iterable, Iterator, Sequence
from functools import partial
from typing import Any

import msgspec
import psutil  # type: ignore[import-untyped]  # pulled in by rerun-sdk; no stubs installed
import pytest
import zenoh

from fleet.node.zsession import child_args
from fleet.wire import keys
from fleet.wire.messages import ENCODING, Body, Command, Frame, Telemetry, encode
from tests.agent_model import AgentModel, check_stream
from tests.conftest import Recorder, Spawn, Spawned, wait_until
from tests.live.watch import ROBOTS, Watch
from tests.robot_agent.helpers import SCENARIO, Run, lockstep_run, make_frame

START = 60.0  # s, bound on the agents' start-up (imports, Zenoh session)
WAIT = 30.0  # s, bound on anything else
PERIOD = 0.02  # s, the scenario's frame period (50 Hz)
K0 = 664  # a frame of the 20 s run from which every robot's commands are unsaturated
MB = 1 << 20


@pytest.fixture(scope="module")
def run() -> Run:
    """20 s of paper-test1 in lockstep: realistic frames, robots near the formation late on."""
    return lockstep_run(duration=20.0)


class Fleet:
    """Robot-agents of paper-test1 started by the test, what they publish, and the frames."""

    def __init__(self, spawn: Spawn, router: str, bus: zenoh.Session, fleet: str) -> None:
        self._spawn = spawn
        self._router = router
        self.name = fleet
        self.watch = Watch(bus, fleet)
        self._resources = contextlib.ExitStack()
        self.frames = self._resources.enter_context(
            bus.declare_publisher(keys.frame(fleet), encoding=zenoh.Encoding(ENCODING))
        )
        self.agents: dict[str, Spawned] = {}
        self.sent_at: dict[int, float] = {}  # frame seq -> time.time() when published

    def start(self, robots: Sequence[str], speed: float = 1.0) -> None:
        for robot in robots:
            args = ["-m", "robot_agent", str(SCENARIO), "--robot", robot, "--speed", f"{speed:g}"]
            self.agents[robot] = self._spawn([*args, *child_args(self._router, self.name)])
        wait_until(
            lambda: self.watch.alive >= set(robots), START, f"the tokens of {', '.join(robots)}"
        )

    def put(self, frame: Frame | bytes) -> None:
        if isinstance(frame, Frame):
            self.sent_at[frame.seq] = time.time()
            self.frames.put(encode(frame))
        else:
            self.frames.put(frame)

    def feed(self, frames: Iterable[Frame | bytes], period: float = PERIOD) -> None:
        """Publish ``frames`` one every ``period`` s of wall time, on a fixed schedule."""
        due = time.monotonic()
        for frame in frames:
            time.sleep(max(due - time.monotonic(), 0.0))
            self.put(frame)
            due += period

    def cmds(self, robot: str) -> list[Command]:
        with self.watch.lock:
            return list(self.watch.cmds[robot])

    def reports(self, robot: str) -> list[Telemetry]:
        with self.watch.lock:
            return list(self.watch.telemetry[robot])

    def report_for(self, robot: str, frame_seq: int) -> Telemetry:
        """``robot``'s telemetry for ``frame_seq``, waiting for it."""
        wait_until(
            lambda: any(t.frame_seq == frame_seq for t in self.reports(robot)),
            WAIT,
            f"{robot}'s answer to frame {frame_seq}",
        )
        return next(t for t in self.reports(robot) if t.frame_seq == frame_seq)

    def command_for(self, robot: str, frame_seq: int) -> Command:
        wait_until(
            lambda: any(c.frame_seq == frame_seq for c in self.cmds(robot)),
            WAIT,
            f"{robot}'s command for frame {frame_seq}",
        )
        return next(c for c in self.cmds(robot) if c.frame_seq == frame_seq)

    def answered(self, robot: str, frame_seq: int) -> bool:
        return any(c.frame_seq == frame_seq for c in self.cmds(robot))

    def alive(self) -> None:
        for robot, proc in self.agents.items():
            assert proc.poll() is None, f"{robot}'s agent exited"

    def close(self) -> None:
        self._resources.close()


@pytest.fixture
def fleet(spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str) -> Iterator[Fleet]:
    started = Fleet(spawn, router, bus, fleet_name)
    yield started
    started.close()


def _plain(frame: Frame) -> dict[str, Any]:
    """``frame`` as the plain map any msgpack client would send (no msgspec validation)."""
    out: dict[str, Any] = msgspec.to_builtins(frame)
    return out


def _spoiled(frame: Frame, body: str, field: str, value: float) -> bytes:
    """``frame`` with ``field`` of ``body`` (still marked valid) set to ``value``."""
    plain = _plain(frame)
    spoiled = next(b for b in plain["bodies"] if b["id"] == body)
    spoiled[field] = value
    assert spoiled["valid"] is True
    return msgspec.msgpack.encode(plain)


def _fresh(run: Run, robot: str, frame: Frame) -> tuple[float, float]:
    """The command a freshly started agent of ``robot`` gives for ``frame``."""
    expected = AgentModel(run.team, robot).compute(frame, stale=False)
    return expected.v, expected.w


def _carried(
    run: Run, robot: str, before: Sequence[Command], frames: dict[int, Frame], frame: Frame
) -> tuple[float, float]:
    """The command for ``frame`` with the PID state that the agent's commands ``before`` it
    left, carried on as if ``frame`` came next on a live stream: what the agent would send
    without a restart."""
    model = AgentModel(run.team, robot)
    for c in before:
        if c.frame_seq < 0:
            model.stale = True
        else:
            model.answer(frames[c.frame_seq])
    model.stale, model.restart = False, False
    model.last_stamp = frame.stamp - PERIOD  # no jump, no gap: the PID carries on
    expected = model.compute(frame, stale=False)
    assert expected.ok
    return expected.v, expected.w


def _first_from(fleet: Fleet, robot: str, seqs: range) -> Command:
    """``robot``'s first command for a frame in ``seqs`` (the agent may skip frames that a
    newer one overwrote before it took them)."""
    wait_until(
        lambda: any(c.frame_seq in seqs for c in fleet.cmds(robot)),
        WAIT,
        f"{robot}'s command for a frame in {seqs}",
    )
    return next(c for c in fleet.cmds(robot) if c.frame_seq in seqs)


def _live_from_first_frame(reports: Sequence[Telemetry]) -> bool:
    """No stale report from the first frame answered on: the stream was live throughout."""
    first = next(k for k, t in enumerate(reports) if t.frame_seq >= 0)
    return all(t.status != "stale" for t in reports[first:])


def _check_all(fleet: Fleet, run: Run, frames: dict[int, Frame], robots: Iterable[str]) -> None:
    """Every command each agent sent is the pure step's, bit for bit."""
    for robot in robots:
        checked, wrong = check_stream(run.team, robot, frames, fleet.cmds(robot))
        assert checked > 0, robot
        assert wrong == [], robot


def _within_limits(run: Run, command: Command) -> None:
    control = run.scenario.control
    assert abs(command.v) <= control.v_max
    assert abs(command.w) <= control.w_max


# ----- non-finite numbers ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ("body", "field", "value"),
    [("r1", "x", math.nan), ("r2", "yaw", math.inf), ("t3", "y", -math.inf)],
    ids=["own-x-nan", "teammate-yaw-inf", "target-y-minus-inf"],
)
def test_a_non_finite_number_in_a_valid_body_is_dropped_and_counted(
    fleet: Fleet, run: Run, body: str, field: str, value: float
) -> None:
    fleet.start(["r1"])
    frames = {seq: make_frame(run, K0 + seq, seq=seq) for seq in (1, 2, 3)}
    fleet.put(frames[1])
    assert fleet.report_for("r1", 1).status == "ok"
    fleet.put(_spoiled(frames[2], body, field, value))
    fleet.put(frames[3])
    after = fleet.report_for("r1", 3)
    assert (after.status, after.dropped) == ("ok", 1)
    assert not fleet.answered("r1", 2)
    assert not any(t.frame_seq == 2 for t in fleet.reports("r1"))
    fleet.alive()
    del frames[2]
    _check_all(fleet, run, frames, ["r1"])
    assert "dropped malformed message" in fleet.agents["r1"].output()


def test_nan_in_a_body_marked_invalid_is_taken_as_occluded(fleet: Fleet, run: Run) -> None:
    """NaN in an occluded teammate is the wire's way to say occluded: the frame is used, the
    teammate left out of the alignment."""
    fleet.start(["r1"])
    frame = make_frame(run, K0, seq=1, invalid={"r3"})
    assert all(math.isnan(b.x) for b in frame.bodies if b.id == "r3")
    fleet.put(frame)
    report = fleet.report_for("r1", 1)
    assert (report.status, report.dropped) == ("ok", 0)
    command = fleet.command_for("r1", 1)
    assert (command.v, command.w) == _fresh(run, "r1", frame)
    whole = make_frame(run, K0, seq=1)  # the premise: without r3 the command is another
    assert _fresh(run, "r1", whole) != (command.v, command.w)


# ----- duplicate body ids ---------------------------------------------------------------------


def _with_twice(frame: Frame, ident: str, dx: float) -> Frame:
    """``frame`` with a second body ``ident``, ``dx`` m to the side of the first."""
    first = next(b for b in frame.bodies if b.id == ident)
    ghost = Body(id=ident, kind=first.kind, x=first.x + dx, y=first.y, yaw=first.yaw)
    return msgspec.structs.replace(frame, bodies=[*frame.bodies, ghost])


def test_a_body_id_twice_gives_zero_with_status_invalid_naming_it(fleet: Fleet, run: Run) -> None:
    fleet.start(["r1"])
    frames = {seq: make_frame(run, K0 + seq, seq=seq) for seq in range(1, 6)}
    frames[2] = _with_twice(frames[2], "r2", 0.5)  # a teammate twice
    frames[3] = _with_twice(frames[3], "r1", -0.5)  # the robot itself twice
    frames[4] = _with_twice(frames[4], "t2", 0.3)  # a person twice
    fleet.put(frames[1])
    assert fleet.command_for("r1", 1).v != 0.0
    zeros_ms = []
    for seq, ident in ((2, "r2"), (3, "r1"), (4, "t2")):
        fleet.put(frames[seq])
        report = fleet.report_for("r1", seq)
        command = fleet.command_for("r1", seq)
        assert report.status == "invalid"
        assert f"body id {ident!r} appears twice" in report.reason
        assert (command.v, command.w) == (0.0, 0.0)
        zeros_ms.append((command.sent - fleet.sent_at[seq]) * 1e3)
    fleet.put(frames[5])
    assert fleet.report_for("r1", 5).status == "ok"
    assert (fleet.command_for("r1", 5).v, fleet.command_for("r1", 5).w) == _fresh(
        run, "r1", frames[5]
    )
    fleet.alive()
    _check_all(fleet, run, frames, ["r1"])
    print(f"FIGURE duplicate-id: zero sent {max(zeros_ms):.1f} ms (max of 3) after the frame")


# ----- seq going back -------------------------------------------------------------------------


def test_a_seq_that_goes_back_is_ignored_while_live_and_taken_after_a_stale_gap(
    fleet: Fleet, run: Run
) -> None:
    """Live (frames every 20 ms; at --speed 0.25 the agent goes stale after 240 ms of wall
    time, so no scheduling hiccup makes the stream look stopped): a frame with a lower seq is
    not acted on. After a stale gap, a source that restarted from seq 0, its stamps back too,
    is taken at once with a fresh PID."""
    fleet.start(["r1"], speed=0.25)
    live = [make_frame(run, K0 + j, seq=100 + j) for j in range(40)]
    back = make_frame(run, K0 + 21, seq=50)  # between 120 and 121, newest stamp, lower seq
    fleet.feed([*live[:21], back, *live[21:]])
    fleet.report_for("r1", 139)
    assert not fleet.answered("r1", 50)
    reports = fleet.reports("r1")
    assert {t.status for t in reports if t.frame_seq >= 0} == {"ok"}
    assert _live_from_first_frame(reports)  # the premise: live throughout, as meant
    n = len(reports)
    wait_until(
        lambda: any(t.status == "stale" for t in fleet.reports("r1")[n:]), WAIT, "a stale zero"
    )
    restarted = [make_frame(run, K0 - 300 + j, seq=j) for j in range(5)]
    fleet.feed(restarted)
    first = _first_from(fleet, "r1", range(5))
    assert fleet.report_for("r1", first.frame_seq).status == "ok"
    assert (first.v, first.w) == _fresh(run, "r1", restarted[first.frame_seq])
    fleet.report_for("r1", 4)
    frames = {f.seq: f for f in [*live, *restarted]}
    _check_all(fleet, run, frames, ["r1"])
    taken_ms = (first.sent - fleet.sent_at[first.frame_seq]) * 1e3
    print(
        f"FIGURE seq-back: the lower-seq frame not acted on (live); the restarted source's "
        f"frame {first.frame_seq} answered {taken_ms:.1f} ms after it was published"
    )


# ----- stamps that jump -----------------------------------------------------------------------


@pytest.mark.parametrize("jump", [10.0, -10.0], ids=["plus-10s", "minus-10s"])
def test_stamps_that_jump_restart_the_pid_and_the_first_command_is_a_fresh_agents(
    fleet: Fleet, run: Run, jump: float
) -> None:
    """A live stream (as above, --speed 0.25) whose stamps jump by ``jump`` at frame 25: the
    first command after it is the one a freshly started agent gives for the same frame (no
    integral of the jump, no derivative kick), within the limits; carried on, the PID would
    have given another (+10 s: the integral at its bound at once; -10 s: frozen)."""
    fleet.start(["r1"], speed=0.25)
    frames = {seq: make_frame(run, K0 + seq, seq=seq) for seq in range(50)}
    for seq in range(25, 50):
        frames[seq] = msgspec.structs.replace(frames[seq], stamp=frames[seq].stamp + jump)
    fleet.feed(frames.values())
    fleet.report_for("r1", 49)
    assert _live_from_first_frame(fleet.reports("r1"))  # the premise: live, as meant
    first = _first_from(fleet, "r1", range(25, 50))
    report = fleet.report_for("r1", first.frame_seq)
    assert report.status == "ok"
    assert (first.v, first.w) == _fresh(run, "r1", frames[first.frame_seq])
    assert report.pid_i == report.pid_d == (0.0, 0.0)
    _within_limits(run, first)
    cmds = fleet.cmds("r1")
    carried = _carried(run, "r1", cmds[: cmds.index(first)], frames, frames[first.frame_seq])
    assert carried != (first.v, first.w)
    _check_all(fleet, run, frames, ["r1"])
    print(
        f"FIGURE stamp jump {jump:+g} s: first command (v, w) = ({first.v:.4f}, {first.w:.4f}), "
        f"a fresh agent's bit for bit; the PID carried on would give ({carried[0]:.4f}, "
        f"{carried[1]:.4f})"
    )


# ----- a 1 MB payload -------------------------------------------------------------------------


def _big_frame(frame: Frame, size: int) -> Frame:
    """``frame`` plus bodies of robots outside the team, about ``size`` bytes in all."""
    extra = [Body(id=f"x{k}", kind="robot", x=float(k), y=0.5, yaw=0.25) for k in range(size // 60)]
    return msgspec.structs.replace(frame, bodies=[*frame.bodies, *extra])


def test_a_1_mb_payload_is_dropped_before_decoding_and_not_kept(fleet: Fleet, run: Run) -> None:
    """1 MB of garbage, and a well-formed 1 MB frame (thousands of bodies outside the team),
    are each over the frame size limit: counted and dropped before decoding, so the good frame
    sent right after is answered at once. Sent 25 times each, twice over: the agent's resident
    memory does not grow with the second batch, so nothing is kept."""
    fleet.start(["r1"])
    agent = psutil.Process(fleet.agents["r1"].pid)
    frames: dict[int, Frame] = {}
    rss = []
    handled_ms = []
    for batch in range(2):
        for k in range(25):
            seq = 25 * batch + k
            fleet.put(os.urandom(MB))
            frames[seq] = make_frame(run, K0 + seq, seq=seq)
            payload = encode(_big_frame(frames[seq], MB))
            assert len(payload) >= MB
            fleet.put(payload)
            fleet.put(frames[seq])
            fleet.sent_at[seq] = time.time()
            command = fleet.command_for("r1", seq)
            handled_ms.append((command.sent - fleet.sent_at[seq]) * 1e3)
            assert fleet.report_for("r1", seq).status == "ok"
        rss.append(agent.memory_info().rss / MB)
    assert fleet.report_for("r1", 49).dropped == 100  # each big frame too: before, 50
    fleet.alive()
    _check_all(fleet, run, frames, ["r1"])
    assert rss[1] - rss[0] < 15.0, rss  # kept, the 50 MB of the batch would show
    print(
        f"FIGURE 1 MB payload: 50 garbage and 50 well-formed dropped and counted, the good "
        f"frame after each answered in {sorted(handled_ms)[len(handled_ms) // 2]:.1f} ms "
        f"median, {max(handled_ms):.1f} ms max; agent RSS {rss[0]:.1f} MB after 50 MB, "
        f"{rss[1]:.1f} MB after 100 MB"
    )


# ----- mocap silent -------------------------------------------------------------------------


def test_mocap_silent_for_2_s_gives_stale_zeros_then_resumes_without_a_jump(
    fleet: Fleet, run: Run
) -> None:
    """Real timing (--speed 1): 1 s of frames, 2 s of silence, then the frames again, 2 s of
    frame time later. During the silence: zeros with status stale at the frame rate; after
    it, the first command is a fresh agent's (the PID restarted: no integral or derivative
    carried across the gap), within the limits."""
    fleet.start(["r1"])
    frames = {seq: make_frame(run, K0 + seq, seq=seq) for seq in range(50)}
    frames |= {seq: make_frame(run, K0 + seq + 100, seq=seq) for seq in range(50, 100)}
    fleet.feed(frames[seq] for seq in range(50))
    last = fleet.command_for("r1", 49)
    time.sleep(2.0)  # the silence itself, not a wait for something
    fleet.feed(frames[seq] for seq in range(50, 100))
    fleet.report_for("r1", 99)
    first = _first_from(fleet, "r1", range(50, 100))
    cmds = fleet.cmds("r1")
    gap = cmds[cmds.index(last) + 1 : cmds.index(first)]
    told = {t.seq: t for t in fleet.reports("r1")}
    assert len(gap) >= 50  # about 100, one per frame period of the 2 s: they began in time
    assert all((c.v, c.w, c.frame_seq) == (0.0, 0.0, -1) for c in gap)
    assert {told[c.seq].status for c in gap} == {"stale"}
    first_zero_ms = (gap[0].sent - fleet.sent_at[49]) * 1e3  # a figure (the window is 60 ms)
    spacing = [(b.sent - a.sent) * 1e3 for a, b in itertools.pairwise(gap)]
    report = told[first.seq]
    assert report.status == "ok"
    assert (first.v, first.w) == _fresh(run, "r1", frames[first.frame_seq])
    assert report.pid_i == report.pid_d == (0.0, 0.0)
    _within_limits(run, first)
    carried = _carried(run, "r1", cmds[: cmds.index(first)], frames, frames[first.frame_seq])
    assert carried != (first.v, first.w)  # the premise: a carried PID gives another command
    _check_all(fleet, run, frames, ["r1"])
    print(
        f"FIGURE mocap silent 2 s: first stale zero {first_zero_ms:.1f} ms after the last frame,"
        f" {len(gap)} zeros {sorted(spacing)[len(spacing) // 2]:.1f} ms apart (median); "
        f"first command after (v, w) = ({first.v:.4f}, {first.w:.4f}), a fresh agent's; "
        f"carried ({carried[0]:.4f}, {carried[1]:.4f})"
    )


# ----- a robot occluded for 1 s -------------------------------------------------------------


def test_a_robot_occluded_for_1_s_stops_while_the_others_carry_on_without_it(
    fleet: Fleet, run: Run
) -> None:
    """r3 ``valid = false`` for 50 frames (1 s): r3's agent sends zeros with status invalid;
    every other agent answers every frame, aligning the four robots the frame has (the same
    a_rot in all four, not the five-robot one); afterwards r3 drives again and all five align
    as five. Every command of every agent is the pure step's."""
    fleet.start(ROBOTS)
    frames = {seq: make_frame(run, K0 + seq, seq=seq) for seq in range(100)}
    hidden = range(25, 75)
    for seq in hidden:
        frames[seq] = make_frame(run, K0 + seq, seq=seq, invalid={"r3"})
    fleet.feed(frames.values())
    for robot in ROBOTS:
        fleet.report_for(robot, 99)
    fleet.alive()
    reports = {r: {t.frame_seq: t for t in fleet.reports(r)} for r in ROBOTS}
    cmds = {r: {c.frame_seq: c for c in fleet.cmds(r)} for r in ROBOTS}
    r3_hidden = [reports["r3"][s] for s in hidden if s in reports["r3"]]
    assert r3_hidden
    assert {t.status for t in r3_hidden} == {"invalid"}
    assert all((cmds["r3"][s].v, cmds["r3"][s].w) == (0.0, 0.0) for s in hidden if s in cmds["r3"])
    model = AgentModel(run.team, "r1")
    others = [r for r in ROBOTS if r != "r3"]
    answered = 0
    for seq in hidden:
        got = {r: reports[r][seq] for r in others if seq in reports[r]}
        answered += len(got)
        assert {t.status for t in got.values()} <= {"ok"}, seq
        expected = model.compute(frames[seq], stale=False).a_rot
        assert {t.a_rot for t in got.values()} <= {expected}, seq
        whole = model.compute(make_frame(run, K0 + seq, seq=seq), stale=False).a_rot
        assert whole != expected, seq  # the premise: without r3 the alignment is another
    after = [s for s in range(75, 100) if s in reports["r3"]]
    assert after
    assert reports["r3"][after[0]].status == "ok"
    assert cmds["r3"][after[0]].v != 0.0
    whole_team = model.compute(frames[99], stale=False).a_rot  # all five aligned as five again
    assert {reports[r][99].a_rot for r in ROBOTS} == {whole_team}
    _check_all(fleet, run, frames, ROBOTS)
    onset = next(s for s in hidden if s in cmds["r3"])
    zero_ms = (cmds["r3"][onset].sent - fleet.sent_at[onset]) * 1e3
    print(
        f"FIGURE occluded 1 s: r3 zero {zero_ms:.1f} ms after the first occluded frame; the "
        f"others answered {answered} of {len(others) * len(hidden)} occluded frames; r3 back "
        f"at frame {after[0]} (the first valid one is 75)"
    )


# ----- the bridge ---------------------------------------------------------------------------


def test_the_bridge_never_publishes_bad_frames_from_its_source(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, run: Run
) -> None:
    """From the sim source (``sim/truth``): NaN and infinity in a valid body, an id twice and
    1 MB of garbage are counted and dropped; the good frames around them go out."""
    with (
        bus.declare_publisher(keys.truth(fleet_name), encoding=zenoh.Encoding(ENCODING)) as truth,
        Recorder(bus, keys.frame(fleet_name)) as mocap,
    ):
        bridge = spawn(["-m", "mocap_bridge", "--source", "sim", *child_args(router, fleet_name)])
        probe = iter(range(1000, 100_000))

        def forwarded() -> bool:
            assert bridge.poll() is None, "the bridge exited"
            truth.put(encode(make_frame(run, K0, seq=next(probe))))
            return len(mocap) > 0

        wait_until(forwarded, START, "the bridge to forward a probe frame")
        good = {seq: make_frame(run, K0 + seq, seq=seq) for seq in range(1, 7)}
        bad = {
            2: _spoiled(good[2], "r2", "x", math.nan),
            3: _spoiled(good[3], "t1", "yaw", math.inf),
            4: encode(_with_twice(good[4], "r4", 0.5)),
            5: os.urandom(MB),
        }
        for seq in range(1, 7):
            truth.put(bad.get(seq, encode(good[seq])))
        wait_until(lambda: 6 in {f.seq for f in mocap.decoded(Frame)}, WAIT, "frame 6 out")
        assert bridge.poll() is None
        assert bridge.stop(signal.SIGINT) == 0
        out = {f.seq for f in mocap.decoded(Frame) if f.seq < 1000}
    assert out == {1, 6}
    last = bridge.output().strip().splitlines()[-1]
    assert "dropped 4 malformed" in last
    assert "body id 'r4' appears twice" in bridge.output()


def _out(mocap: Recorder, seq: int) -> bool:
    """Whether frame ``seq`` came out on ``mocap/frame``."""
    return seq in {f.seq for f in mocap.decoded(Frame)}


def test_the_bridge_drops_1_mb_payloads_from_its_source_without_keeping_them(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, run: Run
) -> None:
    """50 MB of 1 MB garbage on ``sim/truth``, twice: each payload counted and dropped, a good
    frame after each batch forwarded, and the bridge's memory flat over the second batch."""
    with (
        bus.declare_publisher(keys.truth(fleet_name), encoding=zenoh.Encoding(ENCODING)) as truth,
        Recorder(bus, keys.frame(fleet_name)) as mocap,
    ):
        bridge = spawn(["-m", "mocap_bridge", "--source", "sim", *child_args(router, fleet_name)])
        probe = iter(range(1000, 100_000))

        def forwarded() -> bool:
            assert bridge.poll() is None, "the bridge exited"
            truth.put(encode(make_frame(run, K0, seq=next(probe))))
            return len(mocap) > 0

        wait_until(forwarded, START, "the bridge to forward a probe frame")
        process = psutil.Process(bridge.pid)
        rss = []
        for batch in (1, 2):
            for _ in range(50):
                truth.put(os.urandom(MB))
            truth.put(encode(make_frame(run, K0 + batch, seq=batch)))
            wait_until(partial(_out, mocap, batch), WAIT, f"the good frame after batch {batch}")
            rss.append(process.memory_info().rss / MB)
        assert bridge.stop(signal.SIGINT) == 0
    assert "dropped 100 malformed" in bridge.output().strip().splitlines()[-1]
    assert rss[1] - rss[0] < 15.0, rss  # kept, the 50 MB of the batch would show
    print(
        f"FIGURE bridge 1 MB payloads: 100 dropped and counted; RSS {rss[0]:.1f} MB after 50 MB,"
        f" {rss[1]:.1f} MB after 100 MB"
    )

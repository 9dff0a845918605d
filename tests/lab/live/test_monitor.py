"""``lab.live.monitor`` on synthetic flows: what ``fleet up``'s report.json says about a run.

Each test feeds a ``FlowLog`` the msgpack payloads the fleet's processes publish (built with
``fleet.wire.messages``), with arrival times set by a fake clock in place of the monitor's
``time`` module, and checks the report against numbers worked out by hand. A monitor that
always reported zero, or measured every frame, or took any robot's command as the last one,
fails them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable

import msgspec
import numpy as np
import pytest

from fleet.config.bind import control_params
from fleet.config.loader import decode_scenario
from fleet.config.paths import frame_count
from fleet.config.schema import Scenario
from fleet.control.agent import first_frame_slots
from fleet.control.formation import reference_positions
from fleet.control.robots import WAFFLE_PI
from fleet.control.types import FloatArray
from fleet.wire import keys
from fleet.wire.messages import Body, Command, Frame, Status, Telemetry, encode
from lab.eval.metrics import FrameMeter, Report
from lab.eval.series import RunSeries
from lab.live import monitor
from lab.live.monitor import FlowLog, LiveReport, frame_arrays, live_report

SCENARIO = """
name = "monitor"
duration = 0.4
rate = 25.0
[control]
d = 1.0
[[robots]]
id = "a"
pose = [2.0, 0.0, 0.0]
[[robots]]
id = "b"
pose = [-1.0, 1.8, 1.0]
[[robots]]
id = "c"
pose = [-1.0, -1.8, -2.0]
[[targets]]
id = "t1"
path = [[0.0, 0.0, 0.0], [4.0, 0.4, 0.0]]
[[targets]]
id = "t2"
path = [[0.0, 0.5, 0.3], [4.0, 0.9, 0.3]]
"""

IDS = ("a", "b", "c")
FLEET = "test"
T0 = 5000.0  # s, wall clock of frame 0's publication
PERIOD = 0.04  # s, 25 Hz
FRAMES = 10


class Clock:
    """Stands in for the monitor's ``time`` module: ``time()`` is whatever the test says."""

    def __init__(self) -> None:
        self.now = 0.0

    def time(self) -> float:
        return self.now


@pytest.fixture
def scenario() -> Scenario:
    return decode_scenario(SCENARIO, "monitor.toml")


@pytest.fixture
def clock(monkeypatch: pytest.MonkeyPatch) -> Clock:
    fake = Clock()
    monkeypatch.setattr(monitor, "time", fake)
    return fake


def robot_pose(k: int, i: int) -> tuple[float, float, float]:
    """A pose that differs per frame and per robot, near a circle of radius 2 around t1."""
    angle = 2.0 * math.pi * i / 3 + 0.05 * k
    return (2.0 * math.cos(angle), 2.0 * math.sin(angle), angle + math.pi / 2)


def target_xy(k: int) -> list[tuple[float, float]]:
    return [(0.01 * k, 0.0), (0.5 + 0.01 * k, 0.3)]


def bodies(k: int, *, invalid: Iterable[str] = (), absent: Iterable[str] = ()) -> list[Body]:
    out = []
    for i, rid in enumerate(IDS):
        if rid in absent:
            continue
        if rid in invalid:
            out.append(
                Body(id=rid, kind="robot", x=math.nan, y=math.nan, yaw=math.nan, valid=False)
            )
        else:
            x, y, yaw = robot_pose(k, i)
            out.append(Body(id=rid, kind="robot", x=x, y=y, yaw=yaw))
    for j, (x, y) in enumerate(target_xy(k)):
        out.append(Body(id=f"t{j + 1}", kind="target", x=x, y=y))
    return out


def frame(k: int, body_list: list[Body] | None = None, sent: float | None = None) -> Frame:
    return Frame(
        seq=k,
        stamp=k * PERIOD,
        bodies=bodies(k) if body_list is None else body_list,
        sent=T0 + k * PERIOD if sent is None else sent,
    )


def vw(k: int, i: int) -> tuple[float, float]:
    """A command that differs per frame and per robot (and is exact in binary)."""
    return (0.125 + k / 64 + i / 8, -0.5 + k / 32 - i / 4)


class Wire:
    """Publishes onto a FlowLog as ``fleet up``'s subscribers would, at times the test sets."""

    def __init__(self, flow: FlowLog, clock: Clock) -> None:
        self.flow = flow
        self.clock = clock

    def frame(self, f: Frame, at: float | None = None) -> None:
        self.clock.now = f.sent + 0.0002 if at is None else at
        self.flow.on_frame(keys.frame(FLEET), encode(f))

    def command(
        self, robot: str, frame_seq: int, at: float, v: float = 0.0, w: float = 0.0
    ) -> None:
        self.clock.now = at
        cmd = Command(seq=frame_seq, stamp=frame_seq * PERIOD, frame_seq=frame_seq, v=v, w=w)
        self.flow.on_command(robot, keys.cmd(FLEET, robot), encode(cmd))

    def telemetry(
        self,
        robot: str,
        frame_seq: int,
        a_rot: float,
        status: Status = "ok",
        at: float = 0.0,
        *,
        active: bool = False,
        infeasible: bool = False,
    ) -> None:
        self.clock.now = at
        tel = Telemetry(
            robot=robot,
            seq=frame_seq,
            frame_seq=frame_seq,
            stamp=frame_seq * PERIOD,
            status=status,
            a_rot=a_rot,
            safety_active=active,
            safety_infeasible=infeasible,
        )
        self.flow.on_telemetry(robot, keys.telemetry(FLEET, robot), encode(tel))

    def raw(self, kind: str, payload: bytes, robot: str = "a") -> None:
        if kind == "frame":
            self.flow.on_frame(keys.frame(FLEET), payload)
        elif kind == "cmd":
            self.flow.on_command(robot, keys.cmd(FLEET, robot), payload)
        else:
            self.flow.on_telemetry(robot, keys.telemetry(FLEET, robot), payload)

    def answer(self, k: int, latencies_ms: dict[str, float], sent: float | None = None) -> None:
        """Every robot in ``latencies_ms`` answers frame ``k`` that many ms after its ``sent``."""
        base = T0 + k * PERIOD if sent is None else sent
        for rid, ms in latencies_ms.items():
            v, w = vw(k, IDS.index(rid))
            self.command(rid, k, base + ms * 1e-3, v, w)


def report_of(scenario: Scenario, flow: FlowLog) -> tuple[LiveReport, RunSeries]:
    gains = dataclasses.asdict(control_params(scenario.control).gains)
    return live_report(scenario, gains, flow, speed=1.0, restarts=dict.fromkeys(IDS, 0))


@pytest.fixture
def wire(clock: Clock) -> Wire:
    return Wire(FlowLog(), clock)


# ---- latency ------------------------------------------------------------------------------


def test_latency_is_from_sent_to_the_last_agents_command(scenario: Scenario, wire: Wire) -> None:
    # Frame k's last command arrives k + 1 ms after its sent stamp, from a different robot each
    # frame; the two others arrive well before. A monitor that took the first (or any one
    # robot's) command would measure 0.3 ms somewhere.
    for k in range(FRAMES):
        wire.frame(frame(k))
        last = IDS[k % 3]
        wire.answer(k, {rid: (k + 1.0 if rid == last else 0.3) for rid in IDS})
    report, _ = report_of(scenario, wire.flow)
    # np.percentile's linear interpolation over 1..10 ms: p50 = 5.5, p99 = 1 + 0.99 * 9.
    assert report.latency_ms_p50 == pytest.approx(5.5, abs=1e-6)
    assert report.latency_ms_p99 == pytest.approx(9.91, abs=1e-6)
    assert report.latency_ms_max == pytest.approx(10.0, abs=1e-6)
    assert report.frames_missed == {"a": 0, "b": 0, "c": 0}
    assert report.frames_received == FRAMES


def test_latency_ignores_arrival_order_and_measures_the_latest(
    scenario: Scenario, wire: Wire
) -> None:
    # The commands of frame 0 arrive before the frame itself reaches the monitor (another path
    # through the router): latency still runs from the frame's sent stamp to the last command.
    wire.answer(0, {"a": 4.0, "b": 2.0, "c": 7.0})
    wire.frame(frame(0), at=T0 + 0.009)
    report, _ = report_of(scenario, wire.flow)
    assert report.latency_ms_max == pytest.approx(7.0, abs=1e-6)
    assert report.latency_ms_p50 == pytest.approx(7.0, abs=1e-6)


def test_frames_without_a_sent_stamp_have_no_latency(scenario: Scenario, wire: Wire) -> None:
    # sent = 0 means "unknown" (docs/protocol.md): such frames are measured but not timed.
    wire.frame(frame(0, sent=0.0), at=T0)
    wire.answer(0, {rid: 1.0 for rid in IDS}, sent=T0)
    wire.frame(frame(1))
    wire.answer(1, {rid: 3.0 for rid in IDS})
    report, _ = report_of(scenario, wire.flow)
    assert report.steps == 2
    assert report.latency_ms_max == pytest.approx(3.0, abs=1e-6)
    assert report.latency_ms_p50 == pytest.approx(3.0, abs=1e-6)


# ---- frames missed ------------------------------------------------------------------------


def test_a_missing_command_counts_for_that_robot_and_drops_that_frames_latency(
    scenario: Scenario, wire: Wire
) -> None:
    missing = {3, 7}
    for k in range(FRAMES):
        wire.frame(frame(k))
        if k in missing:
            # a and c answer late; had the frame been timed, the max would read 50 ms
            wire.answer(k, {"a": 50.0, "c": 40.0})
            # b sends a stop without a frame instead: frame_seq -1 answers no frame
            wire.command("b", -1, T0 + k * PERIOD + 0.001)
        else:
            wire.answer(k, {"a": 1.0, "b": 2.0, "c": 2.0 + k / 10})
    report, series = report_of(scenario, wire.flow)
    assert report.frames_missed == {"a": 0, "b": 2, "c": 0}
    timed = [2.0 + k / 10 for k in range(FRAMES) if k not in missing]
    assert report.latency_ms_max == pytest.approx(max(timed), abs=1e-6)
    assert report.latency_ms_p50 == pytest.approx(float(np.median(timed)), abs=1e-6)
    assert report.latency_ms_p99 == pytest.approx(float(np.percentile(timed, 99)), abs=1e-6)
    # the frames are still measured: a missed command does not hide the robots' poses
    assert report.steps == FRAMES
    assert len(series.times) == FRAMES


def test_no_complete_answer_means_no_latency(scenario: Scenario, wire: Wire) -> None:
    for k in range(3):
        wire.frame(frame(k))
        wire.answer(k, {"a": 1.0, "b": 1.0})
    report, _ = report_of(scenario, wire.flow)
    assert report.frames_missed == {"a": 0, "b": 0, "c": 3}
    assert math.isnan(report.latency_ms_p50)
    assert math.isnan(report.latency_ms_p99)
    assert math.isnan(report.latency_ms_max)


# ---- which frames are measured ------------------------------------------------------------


def test_frames_with_an_invalid_or_absent_robot_or_no_target_are_not_measured(
    scenario: Scenario, wire: Wire
) -> None:
    no_target = [
        *bodies(8)[:3],
        Body(id="t1", kind="target", x=math.nan, y=math.nan, valid=False),
        Body(id="t2", kind="target", x=math.nan, y=math.nan, valid=False),
    ]
    special = {
        5: bodies(5, invalid={"c"}),
        6: bodies(6, absent={"a"}),
        8: no_target,
    }
    for k in range(FRAMES):
        wire.frame(frame(k, special.get(k)))
        if k in special:
            # nobody answers these frames and they arrive late: if they were measured they
            # would count as missed and show in the latency
            continue
        wire.answer(k, {"a": 1.0, "b": 1.0, "c": 1.0 + k / 10})
    report, series = report_of(scenario, wire.flow)
    measured = [k for k in range(FRAMES) if k not in special]
    assert report.frames_received == FRAMES
    assert report.steps == len(measured)
    assert report.frames_missed == {"a": 0, "b": 0, "c": 0}
    assert report.latency_ms_max == pytest.approx(1.0 + max(measured) / 10, abs=1e-6)
    assert np.allclose(series.times, [k * PERIOD for k in measured])
    expected_robots = [[robot_pose(k, i) for i in range(3)] for k in measured]
    assert np.allclose(series.robots, expected_robots)
    # the run metrics are those of the measured frames only, against the reference in the
    # slots of the first measured frame (order = angular, the default)
    slots = first_frame_slots("angular", expected_robots[0], target_xy(measured[0]))
    assert slots is not None
    assert report.slots == list(slots)
    reference = reference_positions(3, scenario.control.d0)[list(slots)]
    meter = FrameMeter(reference, scenario.control.d)
    frames = [
        meter(np.asarray(expected_robots[n]), np.asarray(target_xy(k)))
        for n, k in enumerate(measured)
    ]
    assert report.e_At == pytest.approx(float(np.mean([f.e_A for f in frames])))
    assert report.e_g == pytest.approx(float(np.mean([f.g_error for f in frames])))


def test_an_invalid_teammate_frame_is_not_measured_even_when_every_agent_answers(
    scenario: Scenario, wire: Wire
) -> None:
    # With c occluded the agents still answer (they leave c out of the alignment), but the
    # frame has no pose for c, so it cannot be measured against the whole team.
    wire.frame(frame(0))
    wire.answer(0, {rid: 1.0 for rid in IDS})
    wire.frame(frame(1, bodies(1, invalid={"c"})))
    wire.answer(1, {rid: 9.0 for rid in IDS})
    report, series = report_of(scenario, wire.flow)
    assert report.steps == 1
    assert report.latency_ms_max == pytest.approx(1.0, abs=1e-6)
    assert series.times.tolist() == [0.0]


def test_a_frame_that_arrives_twice_is_received_and_measured_once(
    scenario: Scenario, wire: Wire
) -> None:
    wire.frame(frame(0))
    wire.frame(frame(0), at=T0 + 0.5)
    wire.answer(0, {rid: 1.0 for rid in IDS})
    report, _ = report_of(scenario, wire.flow)
    assert report.frames_received == 1
    assert report.steps == 1


def test_no_frame_or_no_complete_frame_is_an_error(scenario: Scenario, wire: Wire) -> None:
    with pytest.raises(RuntimeError, match="no frame reached the monitor"):
        report_of(scenario, wire.flow)
    wire.frame(frame(0, bodies(0, absent={"b"})))
    with pytest.raises(RuntimeError, match="no complete frame"):
        report_of(scenario, wire.flow)


# ---- commands applied ---------------------------------------------------------------------


def test_the_series_holds_the_commands_each_agent_sent_for_each_frame(
    scenario: Scenario, wire: Wire
) -> None:
    # Commands arrive out of robot order and interleaved across frames, as they do over Zenoh.
    for k in range(FRAMES):
        wire.frame(frame(k))
    for k in reversed(range(FRAMES)):
        for rid in ("c", "a", "b"):
            v, w = vw(k, IDS.index(rid))
            wire.command(rid, k, T0 + k * PERIOD + 0.002, v, w)
    report, series = report_of(scenario, wire.flow)
    expected = np.array([[vw(k, i) for i in range(3)] for k in range(FRAMES)])
    assert series.commands.shape == (FRAMES, 3, 2)
    assert np.array_equal(series.commands, expected)
    # the speed metrics are taken on those commands
    r = WAFFLE_PI.characteristic_radius
    V = np.sqrt(expected[..., 0] ** 2 + (r * expected[..., 1]) ** 2)
    assert np.allclose(series.V, V)
    assert report.mean_V == pytest.approx(float(V.mean()))


def test_a_commands_first_arrival_is_kept(scenario: Scenario, wire: Wire) -> None:
    wire.frame(frame(0))
    wire.answer(0, {rid: 1.0 for rid in IDS})
    wire.command("a", 0, T0 + 0.5, v=9.0, w=9.0)  # a duplicate, later and different
    report, series = report_of(scenario, wire.flow)
    assert series.commands[0, 0].tolist() == list(vw(0, 0))
    assert report.latency_ms_max == pytest.approx(1.0, abs=1e-6)


# ---- a_rot consistency --------------------------------------------------------------------


def test_a_rot_mismatch_counts_exactly_the_frames_where_agents_disagree(
    scenario: Scenario, wire: Wire
) -> None:
    disagree = {2, 5, 6}
    for k in range(FRAMES):
        wire.frame(frame(k))
        wire.answer(k, {rid: 1.0 for rid in IDS})
        for rid in IDS:
            a_rot = 0.1 * k + (0.01 if rid == "b" and k in disagree else 0.0)
            wire.telemetry(rid, k, a_rot)
    report, series = report_of(scenario, wire.flow)
    assert report.a_rot_mismatch_frames == len(disagree)
    # the series takes one agent's value per frame; agreeing frames give that shared value
    agreeing = [k for k in range(FRAMES) if k not in disagree]
    assert np.allclose(series.a_rot[agreeing], [0.1 * k for k in agreeing])


def test_a_rot_agreement_is_modulo_two_pi_and_counts_only_ok_telemetry(
    scenario: Scenario, wire: Wire
) -> None:
    wire.frame(frame(0))
    wire.answer(0, {rid: 1.0 for rid in IDS})
    # the same angle on either side of +-pi
    wire.telemetry("a", 0, math.pi - 1e-12)
    wire.telemetry("b", 0, -math.pi + 1e-12)
    wire.telemetry("c", 0, 3 * math.pi)
    # frame 1: c is stale and says so; its a_rot is not a claim about frame 1
    wire.telemetry("a", 1, 0.4)
    wire.telemetry("b", 1, 0.4)
    wire.telemetry("c", 1, 2.0, status="stale")
    # frame 2: one agent only, nothing to disagree with
    wire.telemetry("a", 2, 1.0)
    # frame 3: a difference far below any real disagreement (float noise)
    wire.telemetry("a", 3, 0.7)
    wire.telemetry("b", 3, 0.7 + 1e-12)
    # frame 4: a real one
    wire.telemetry("a", 4, 0.7)
    wire.telemetry("c", 4, 0.7 + 1e-6)
    report, _ = report_of(scenario, wire.flow)
    assert report.a_rot_mismatch_frames == 1


def test_a_frame_without_telemetry_has_nan_a_rot_in_the_series(
    scenario: Scenario, wire: Wire
) -> None:
    for k in range(2):
        wire.frame(frame(k))
        wire.answer(k, {rid: 1.0 for rid in IDS})
    for rid in IDS:
        wire.telemetry(rid, 1, 0.25)
    _, series = report_of(scenario, wire.flow)
    assert math.isnan(series.a_rot[0])
    assert series.a_rot[1] == pytest.approx(0.25)


# ---- forged, lost and late: counted, never reported as nothing ---------------------------

SPACED = 2.0  # s between the frames' publications: HOLD passes while the run goes on


def spaced(k: int) -> Frame:
    return frame(k, sent=T0 + SPACED * k)


def test_a_forged_frame_seq_is_refused_and_every_later_frame_is_measured(
    scenario: Scenario, wire: Wire
) -> None:
    """Issue 22: one command with frame_seq 987654321 opened a seq far ahead, which was measured
    HOLD s later, so every message after it was "late" and the report said frames_missed 0
    for frames it never counted. Refused, it changes nothing but the count."""
    wire.flow.measure(scenario)  # as fleet up does: frames measured as the run goes
    for k in range(FRAMES):
        wire.frame(spaced(k))
        wire.answer(k, {rid: 1.0 for rid in IDS}, sent=T0 + SPACED * k)
        if k == 2:
            wire.command("a", 987654321, T0 + SPACED * k + 0.01, v=0.26)
        wire.flow.pump()
    report, series = report_of(scenario, wire.flow)
    assert report.frames_received == FRAMES
    assert report.refused_messages == 1
    assert (report.late_messages, report.frames_lost) == (0, 0)
    assert report.frames_missed == {"a": 0, "b": 0, "c": 0}
    assert series.commands[:, 0, 0].tolist() == [vw(k, 0)[0] for k in range(FRAMES)]


def test_a_command_a_frame_or_two_ahead_of_its_frame_is_not_refused(
    scenario: Scenario, wire: Wire
) -> None:
    """An agent's answer may overtake its frame on the way to the monitor: within AHEAD it is
    kept, and counted for its frame once that arrives."""
    for k in range(FRAMES):
        wire.answer(k, {rid: 0.1 for rid in IDS}, sent=T0 + k * PERIOD - 0.001)
        wire.frame(frame(k))
    report, _ = report_of(scenario, wire.flow)
    assert report.refused_messages == 0
    assert report.frames_missed == {"a": 0, "b": 0, "c": 0}
    assert report.frames_received == FRAMES


def test_frames_lost_or_late_count_as_missed_for_every_robot(
    scenario: Scenario, wire: Wire
) -> None:
    """Frame 3 never reaches the monitor and frame 4 comes after its seq was measured (the
    robots' commands for both came): neither is measured, so neither can count a command,
    and frames_missed says so for every robot instead of 0."""
    wire.flow.measure(scenario)
    for k in range(FRAMES):
        if k not in (3, 4):
            wire.frame(spaced(k))
        wire.answer(k, {rid: 1.0 for rid in IDS}, sent=T0 + SPACED * k)
        wire.flow.pump()
    wire.frame(spaced(4), at=T0 + SPACED * FRAMES + monitor.HOLD)  # long after seq 4 was measured
    report, _ = report_of(scenario, wire.flow)
    assert report.frames_received == FRAMES - 2
    assert report.frames_lost == 2
    assert report.late_messages == 1
    assert report.frames_missed == {"a": 2, "b": 2, "c": 2}


def test_the_duration_is_the_sim_time_that_flowed_not_the_scenarios(
    scenario: Scenario, wire: Wire
) -> None:
    """The run ended after 4 of the scenario's 10 frames: 4 frames of 40 ms ran."""
    for k in range(4):
        wire.frame(frame(k))
        wire.answer(k, {rid: 1.0 for rid in IDS})
    report, _ = report_of(scenario, wire.flow)
    assert report.duration == pytest.approx(4 * PERIOD)
    assert scenario.duration == pytest.approx(FRAMES * PERIOD)
    full = FlowLog()
    for k in range(FRAMES):
        Wire(full, wire.clock).frame(frame(k))
    assert report_of(scenario, full)[0].duration == pytest.approx(scenario.duration)


# ---- malformed messages -------------------------------------------------------------------


def test_malformed_payloads_are_counted_and_dropped(scenario: Scenario, wire: Wire) -> None:
    good = frame(0)
    wire.frame(good)
    wire.answer(0, {rid: 1.0 for rid in IDS})
    nan_body = msgspec.structs.asdict(good)
    nan_body["seq"] = 1
    nan_body["bodies"] = [msgspec.structs.asdict(b) for b in good.bodies]
    nan_body["bodies"][0]["x"] = math.nan  # a valid body must be finite
    bad_cmd = {"seq": 1, "stamp": 0.0, "frame_seq": 0, "v": math.inf, "w": 0.0}
    bad_tel = {"robot": "a", "seq": 0, "frame_seq": 0, "stamp": 0.0, "status": "dancing"}
    wire.raw("frame", b"\xc1 not msgpack")
    wire.raw("frame", msgspec.msgpack.encode(nan_body))
    wire.raw("cmd", msgspec.msgpack.encode(bad_cmd), robot="b")
    wire.raw("cmd", encode(Command(seq=1, stamp=0.0, frame_seq=0, v=0.1, w=0.2))[:-3])
    wire.raw("telemetry", msgspec.msgpack.encode(bad_tel))
    report, series = report_of(scenario, wire.flow)
    assert report.dropped_messages == 5
    # none of them reached the run: one frame, b's first command kept
    assert report.frames_received == 1
    assert series.commands[0, 1].tolist() == list(vw(0, 1))
    assert report.a_rot_mismatch_frames == 0


def test_well_formed_messages_drop_nothing(scenario: Scenario, wire: Wire) -> None:
    wire.frame(frame(0))
    wire.answer(0, {rid: 1.0 for rid in IDS})
    for rid in IDS:
        wire.telemetry(rid, 0, 0.0)
    report, _ = report_of(scenario, wire.flow)
    assert report.dropped_messages == 0


# ---- contacts, e_c: each body's own radius, the arena and the obstacles ------------------

ROOM = """
name = "room"
duration = 0.4
rate = 25.0
[control]
d = 0.5
[safety]
target_radius = 0.2
[arena]
x = [-3.0, 3.0]
y = [-2.0, 2.0]
[[obstacles]]
id = "pillar"
center = [2.0, -1.0]
radius = 0.1
[[robots]]
id = "a"
pose = [-2.0, 1.0, 0.0]
[[robots]]
id = "b"
pose = [0.0, 1.5, 0.0]
[[robots]]
id = "c"
model = "burger"
pose = [0.0, -1.5, 0.0]
[[targets]]
id = "t1"
radius = 0.4
path = [[0.0, -0.5, 0.0], [4.0, -0.5, 0.0]]
[[targets]]
id = "t2"
path = [[0.0, 0.5, 0.0], [4.0, 0.5, 0.0]]
"""
# a, b: Waffle Pi (body 0.22 m); c: Burger (0.105 m); t1 0.4 m (its own), t2 0.2 m (the default)
ROOM_BASE = {"a": (-2.0, 1.0), "b": (0.0, 1.5), "c": (0.0, -1.5)}  # clear of everything
ROOM_TARGETS = [("t1", -0.5, 0.0), ("t2", 0.5, 0.0)]


def room_frame(k: int, moved: dict[str, tuple[float, float]]) -> Frame:
    xy = {**ROOM_BASE, **moved}
    body_list = [Body(id=rid, kind="robot", x=x, y=y, yaw=0.0) for rid, (x, y) in xy.items()]
    body_list += [Body(id=t, kind="target", x=x, y=y) for t, x, y in ROOM_TARGETS]
    return frame(k, body_list)


def test_contacts_are_counted_with_each_bodys_own_radius_the_arena_and_the_obstacles(
    wire: Wire,
) -> None:
    room = decode_scenario(ROOM, "room.toml")
    moves: list[dict[str, tuple[float, float]]] = [
        {},
        {"a": (-0.5, 0.6)},  # 0.6 m from t1: < 0.22 + 0.4, its own radius (not 0.22 + 0.2)
        {"b": (0.5, 0.45)},  # 0.45 m from t2: > 0.22 + 0.2, t2's (not t1's 0.4)
        {"a": (0.3, 1.5)},  # 0.3 m from b: < 0.22 + 0.22
        {"c": (0.35, 1.5)},  # 0.35 m from b: > 0.22 + 0.105, c's own radius (not 0.22)
        {"a": (-2.85, 1.0)},  # centre inside, body beyond x = -3
        {"c": (2.85, -1.5)},  # body 0.045 m inside x = 3 (a Waffle Pi's would be outside)
        {"c": (2.0, -1.2)},  # 0.2 m from the pillar: < 0.105 + 0.1
        {"c": (2.0, -0.79)},  # 0.21 m from it: > 0.105 + 0.1 (a Waffle Pi's would touch)
        {"a": (-0.5, 0.6), "c": (0.3, 1.5)},  # a touches t1, c touches b: one frame each
    ]
    for k, moved in enumerate(moves):
        wire.frame(room_frame(k, moved))
    report, _ = live_report(room, {}, wire.flow, speed=1.0, restarts={})
    assert report.steps == len(moves)
    assert (
        report.target_contacts,
        report.robot_contacts,
        report.arena_violations,
        report.obstacle_contacts,
    ) == (2, 2, 1, 1)
    # the fixed-distance counts of before (0.44 m between centres) say something else
    assert (report.collisions, report.robot_collisions) == (0, 3)
    assert report.min_robot_target_distance == pytest.approx(0.45, abs=1e-12)


def test_the_series_carries_the_scene_for_the_pictures(wire: Wire) -> None:
    room = decode_scenario(ROOM, "room.toml")
    wire.frame(room_frame(0, {}))
    _, series = live_report(room, {}, wire.flow, speed=1.0, restarts={})
    assert series.robot_radii().tolist() == [0.22, 0.22, 0.105]
    assert series.target_body_radii().tolist() == [0.4, 0.2]
    assert series.arena is not None
    assert series.arena.tolist() == [-3.0, 3.0, -2.0, 2.0]
    assert series.obstacles is not None
    assert series.obstacles.tolist() == [[2.0, -1.0, 0.1]]


def test_e_c_is_the_mean_gap_between_the_distance_to_the_hull_and_d(wire: Wire) -> None:
    room = decode_scenario(ROOM, "room.toml")
    # The hull is the segment (-0.5, 0)-(0.5, 0) and d = 0.5. Distances to it and |gap - d|:
    # frame 0: a 1.5 -> 1.0, b 0.5 -> 0.0, c 0.75 -> 0.25; frame 1: 0.5 -> 0, 0.75 -> 0.25, 0.5 -> 0
    wire.frame(room_frame(0, {"a": (0.0, 1.5), "b": (1.0, 0.0), "c": (0.0, -0.75)}))
    wire.frame(room_frame(1, {"a": (0.0, 0.5), "b": (1.25, 0.0), "c": (0.0, -0.5)}))
    report, _ = live_report(room, {}, wire.flow, speed=1.0, restarts={})
    assert report.e_c == pytest.approx(1.5 / 6, abs=1e-12)
    assert report.e_c_settled == pytest.approx(0.25 / 3, abs=1e-12)  # frame 1 of 2
    per_robot = {rid: r.e_c for rid, r in report.per_robot.items()}
    assert per_robot == pytest.approx({"a": 0.5, "b": 0.125, "c": 0.125}, abs=1e-12)
    assert report.per_robot["c"].e_c_settled == pytest.approx(0.0, abs=1e-12)


# ---- the formation slots: from the first measured frame, as the agents take them -------------

RING = """
name = "ring"
duration = 0.4
rate = 25.0
[control]
d = 1.0
{order}
[[robots]]
id = "a"
pose = [2.0, 0.0, 0.0]
[[robots]]
id = "b"
pose = [-2.0, 0.0, 0.0]
[[robots]]
id = "c"
pose = [0.0, 2.0, 0.0]
[[robots]]
id = "d"
pose = [0.0, -2.0, 0.0]
[[targets]]
id = "t1"
path = [[0.0, 0.0, 0.0], [4.0, 0.0, 0.0]]
"""
RING_IDS = ("a", "b", "c", "d")
# Standing order around the target: b, d, a, c from -pi (a opposite b, c opposite d), so the
# angular slots are a 2, b 0, c 3, d 1; in list order a and b would be neighbours.
STANDING = {"a": 0.1, "b": math.pi + 0.1, "c": math.pi / 2 + 0.1, "d": -math.pi / 2 + 0.1}
ELSEWHERE = {"a": 0.1, "b": math.pi / 2 + 0.1, "c": math.pi + 0.1, "d": -math.pi / 2 + 0.1}


def ring_frame(
    k: int, angles: dict[str, float], *, target: bool = True, absent: Iterable[str] = ()
) -> Frame:
    body_list = [
        Body(id=rid, kind="robot", x=2.0 * math.cos(a), y=2.0 * math.sin(a), yaw=a)
        for rid, a in angles.items()
        if rid not in absent
    ]
    body_list.append(
        Body(id="t1", kind="target", x=0.0, y=0.0)
        if target
        else Body(id="t1", kind="target", x=math.nan, y=math.nan, valid=False)
    )
    return frame(k, body_list)


def ring_rows(angles: dict[str, float]) -> FloatArray:
    return np.array([[2.0 * math.cos(a), 2.0 * math.sin(a), a] for a in angles.values()])


def test_e_a_is_against_the_reference_in_the_slots_of_the_first_measured_frame(
    wire: Wire,
) -> None:
    """Frames 0 (no valid target) and 1 (d absent) are not measured, and the agents could not
    take their slots from them either; frame 2 gives the slots, and the robots stand exactly
    in them: e_A = 0. Frame 0's arrangement would give other slots."""
    ring = decode_scenario(RING.format(order=""), "ring.toml")
    assert ring.control.order == "angular"
    wire.frame(ring_frame(0, ELSEWHERE, target=False))
    wire.frame(ring_frame(1, ELSEWHERE, absent={"d"}))
    for k in range(2, 6):
        wire.frame(ring_frame(k, STANDING))
    report, _ = live_report(ring, {}, wire.flow, speed=1.0, restarts={})
    assert report.steps == 4
    assert report.order == "angular"
    assert report.slots == [2, 0, 3, 1]
    assert report.e_At == pytest.approx(0.0, abs=1e-12)
    assert first_frame_slots("angular", ring_rows(ELSEWHERE).tolist(), [[0.0, 0.0]]) != (
        2,
        0,
        3,
        1,
    )
    # the premise: against the list order the same frames are far from the formation
    listed = FrameMeter(reference_positions(4, 1.0), 1.0)
    assert listed(ring_rows(STANDING), np.zeros((1, 2))).e_A > 0.5


def test_with_order_listed_the_reference_is_in_list_order(wire: Wire) -> None:
    ring = decode_scenario(RING.format(order='order = "listed"'), "ring.toml")
    for k in range(3):
        wire.frame(ring_frame(k, STANDING))
    report, _ = live_report(ring, {}, wire.flow, speed=1.0, restarts={})
    assert (report.order, report.slots, report.slot_mismatch) == ("listed", None, [])
    listed = FrameMeter(reference_positions(4, 1.0), 1.0)
    expected = listed(ring_rows(STANDING), np.zeros((1, 2))).e_A
    assert report.e_At == pytest.approx(expected, abs=1e-12)
    assert expected > 0.5


def test_an_agent_that_took_its_slots_from_another_frame_is_named(wire: Wire) -> None:
    """c's first ok telemetry is for frame 2, where the robots stood in another order: its
    agent built other slots than the monitor measures against. a, b, d began at frame 0."""
    ring = decode_scenario(RING.format(order=""), "ring.toml")
    for k in range(4):
        wire.frame(ring_frame(k, ELSEWHERE if k == 2 else STANDING))
        for rid in RING_IDS:
            if rid != "c" or k >= 2:
                wire.telemetry(rid, k, 0.0)
    wire.telemetry("c", 1, 0.0, status="missing")  # not a step: the slots were not built yet
    report, _ = live_report(ring, {}, wire.flow, speed=1.0, restarts={})
    assert report.slots == [2, 0, 3, 1]
    assert report.slot_mismatch == ["c"]


# ---- the safety filter, from the agents' telemetry -------------------------------------------


def test_filter_active_is_the_share_of_the_agents_told_steps_with_the_filter_on(
    scenario: Scenario, wire: Wire
) -> None:
    """Frame 8 is not measured (c invalid); b's telemetry of frame 4 never came and c's of
    frame 6 is a stale zero: 9 x 3 - 2 = 25 steps known, the filter active in 7 of them and
    infeasible in 2 (what the unmeasured or stale telemetry says does not count)."""
    on = {(0, "a"), (1, "a"), (1, "b"), (3, "c"), (5, "a"), (9, "b"), (9, "c")}
    braked = {(1, "b"), (9, "c")}
    for k in range(FRAMES):
        wire.frame(frame(k, bodies(k, invalid={"c"}) if k == 8 else None))
        wire.answer(k, {rid: 1.0 for rid in IDS})
        for rid in IDS:
            if (k, rid) == (4, "b"):
                continue
            if (k, rid) == (6, "c"):
                wire.telemetry(rid, k, 0.0, status="stale", active=True, infeasible=True)
                continue
            wire.telemetry(
                rid,
                k,
                0.0,
                active=k == 8 or (k, rid) in on,
                infeasible=k == 8 or (k, rid) in braked,
            )
    report, _ = report_of(scenario, wire.flow)
    assert report.steps == 9
    assert report.filter_active == 7 / 25
    assert report.filter_infeasible == 2
    assert (report.safety, report.order) == (True, "angular")


def test_without_telemetry_the_filter_was_never_seen_active(scenario: Scenario, wire: Wire) -> None:
    for k in range(3):
        wire.frame(frame(k))
    report, _ = report_of(scenario, wire.flow)
    assert (report.filter_active, report.filter_infeasible) == (0.0, 0)


def test_safety_false_and_the_order_come_from_the_scenario(wire: Wire) -> None:
    text = SCENARIO.replace("d = 1.0\n", 'd = 1.0\norder = "listed"\n[safety]\nenabled = false\n')
    off = decode_scenario(text, "off.toml")
    wire.frame(frame(0))
    report, _ = report_of(off, wire.flow)
    assert (report.safety, report.order, report.slots) == (False, "listed", None)


def test_the_report_has_every_field_of_the_lockstep_report(scenario: Scenario, wire: Wire) -> None:
    """report.json of ``fleet up`` holds the lockstep report's fields, and more."""
    assert frame_count(scenario) == FRAMES
    wire.frame(frame(0))
    report, _ = report_of(scenario, wire.flow)
    lockstep = set(Report.__struct_fields__)
    assert lockstep <= set(LiveReport.__struct_fields__)
    assert {"target_contacts", "e_c", "filter_active", "order", "safety"} <= lockstep
    assert report.per_robot["a"].e_c >= 0.0


# ---- frame_arrays -------------------------------------------------------------------------


def test_frame_arrays_orders_robots_by_team_and_leaves_nan_for_unseen() -> None:
    f = Frame(
        seq=0,
        stamp=0.0,
        bodies=[
            Body(id="t1", kind="target", x=0.5, y=0.25),
            Body(id="c", kind="robot", x=3.0, y=-3.0, yaw=0.3),
            Body(id="zz", kind="robot", x=9.0, y=9.0),  # not in the team
            Body(id="a", kind="robot", x=1.0, y=-1.0, yaw=0.1),
            Body(id="b", kind="robot", x=math.nan, y=math.nan, valid=False),
            Body(id="t2", kind="target", x=math.nan, y=math.nan, valid=False),
            Body(id="t3", kind="target", x=-0.5, y=0.75),
        ],
    )
    robots, targets = frame_arrays(f, ["a", "b", "c", "d"])
    assert robots.shape == (4, 3)
    assert robots[0].tolist() == [1.0, -1.0, 0.1]
    assert robots[2].tolist() == [3.0, -3.0, 0.3]
    assert np.isnan(robots[[1, 3]]).all()
    assert targets.tolist() == [[0.5, 0.25], [-0.5, 0.75]]


def test_frame_arrays_without_targets_is_an_empty_n_by_2() -> None:
    f = Frame(seq=0, stamp=0.0, bodies=[Body(id="a", kind="robot", x=1.0, y=2.0)])
    robots, targets = frame_arrays(f, ["a"])
    assert robots.tolist() == [[1.0, 2.0, 0.0]]
    assert targets.shape == (0, 2)


def test_frame_arrays_takes_a_robots_first_body_as_the_agents_do() -> None:
    f = Frame(
        seq=0,
        stamp=0.0,
        bodies=[
            Body(id="a", kind="robot", x=1.0, y=2.0, yaw=0.5),
            Body(id="a", kind="robot", x=7.0, y=7.0, yaw=0.0),
            Body(id="b", kind="robot", x=math.nan, y=math.nan, valid=False),
            Body(id="b", kind="robot", x=3.0, y=4.0, yaw=0.0),
        ],
    )
    robots, _ = frame_arrays(f, ["a", "b"])
    assert robots[0].tolist() == [1.0, 2.0, 0.5]
    assert np.isnan(robots[1]).all()  # robot_agent.frames: the first body counts, valid or not


# ---- the active set (re-formation) and the agents' statuses --------------------------------

THREE = {"a": 0.3, "b": 0.3 + 2 * math.pi / 3, "c": 0.3 + 4 * math.pi / 3, "d": 0.5}


def test_e_a_is_against_the_active_sets_reference_and_lone_robots_are_not_measured(
    wire: Wire,
) -> None:
    """a, b, c stand exactly on a 3-robot circle, d (stopped) beside a. With the frames saying
    d is out, e_A is 0 (the k = 3 reference); a frame that names every robot is measured
    against the 4-robot reference (far off); a frame with one robot active is not measured."""
    ring = decode_scenario(RING.format(order='order = "listed"'), "ring.toml")
    for k in range(3):
        f = ring_frame(k, THREE)
        wire.frame(msgspec.structs.replace(f, active=["a", "b", "c"]))
    report, _ = live_report(ring, {}, wire.flow, speed=1.0, restarts={})
    assert report.steps == 3
    assert report.e_At == pytest.approx(0.0, abs=1e-12)
    assert report.frames_unformed == 0

    everyone = Wire(FlowLog(), wire.clock)
    for k in range(3):
        everyone.frame(msgspec.structs.replace(ring_frame(k, THREE), active=list(RING_IDS)))
    everyone.frame(msgspec.structs.replace(ring_frame(3, THREE), active=["a"]))
    full, _ = live_report(ring, {}, everyone.flow, speed=1.0, restarts={})
    assert full.steps == 3  # frame 3 (a alone) is not measured
    assert full.frames_unformed == 1
    assert full.e_At > 0.3


def test_the_report_counts_each_agents_telemetry_by_status(scenario: Scenario, wire: Wire) -> None:
    for k in range(4):
        wire.frame(frame(k))
        wire.answer(k, {"a": 1.0, "b": 1.0, "c": 1.0})
        wire.telemetry("a", k, 0.0, "ok" if k < 2 else "estopped", at=T0 + k * PERIOD)
        wire.telemetry("b", k, 0.0, "inactive", at=T0 + k * PERIOD)
    report, _ = report_of(scenario, wire.flow)
    assert report.statuses == {"a": {"estopped": 2, "ok": 2}, "b": {"inactive": 4}, "c": {}}


# ---- stand-offs ---------------------------------------------------------------------------


def test_a_robot_still_far_from_its_agents_goal_for_over_ten_s_is_counted_stuck(
    scenario: Scenario, wire: Wire
) -> None:
    # 12 s of frames at 25 Hz with every robot still; a's agent says its goal is 1 m away,
    # b's and c's that they are at theirs (0.2 m: under the 0.3 m of "at its goal").
    frames = 300
    for k in range(frames):
        f = frame(k, bodies(0))
        wire.frame(f)
        for i, rid in enumerate(IDS):
            x, y, _ = robot_pose(0, i)
            goal = (x + 1.0, y) if rid == "a" else (x, y + 0.2)
            tel = Telemetry(
                robot=rid,
                seq=k,
                frame_seq=k,
                stamp=f.stamp,
                status="ok",
                desired=goal,
            )
            wire.flow.on_telemetry(rid, keys.telemetry(FLEET, rid), encode(tel))
    report, _ = report_of(scenario, wire.flow)
    assert report.stuck_robots == 1
    # Stuck from the first frame whose 1 s window (25 frames) is full to the last.
    assert report.stuck_s_max == pytest.approx((frames - 25) * PERIOD)
    assert report.per_robot["a"].stuck_s == report.stuck_s_max
    assert report.per_robot["b"].stuck_s == 0.0

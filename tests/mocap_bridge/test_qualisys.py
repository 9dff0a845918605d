"""The qualisys source: the real qtm-rt client against a QTM RT protocol emulator, to agents."""

from __future__ import annotations

import itertools
import math
import re
import signal
import threading
import time
from pathlib import Path

import pytest
import qtm_rt
import zenoh

from fleet.config.rig import Rig, load_rig
from fleet.node.zsession import child_args
from fleet.wire import keys
from fleet.wire.messages import Command, Frame
from lab.bench.qtm_emulator import (
    COMPONENT_6D,
    COMPONENT_6D_EULER,
    Y_UP,
    Pose,
    QtmEmulator,
    component,
    data_packet,
    parameters_xml,
    rotation,
)
from lab.bench.transport import free_port
from mocap_bridge.qualisys_source import (
    BACKOFF,
    MocapClock,
    QualisysError,
    QualisysSource,
    body_names,
    body_slots,
    matrix_yaw,
    parse_address,
    qtm_frame,
    stream_rate,
)
from mocap_bridge.source import RateMonitor
from tests.conftest import Recorder, Spawn, Spawned, wait_until
from tests.mocap_bridge.test_bridge import SCENARIO

RIG = """
name = "qtm-test"
rate = 50.0
rate_tolerance = 0.25
[transform]
units = "mm"
offset = [1.0, 0.0]
[[bodies]]
name = "tb3_1"
id = "r1"
[[bodies]]
name = "helmet_a"
id = "t1"
kind = "target"
[[bodies]]
name = "tb3_9"
id = "r9"
"""
QTM_BODIES = ["stray", "tb3_1", "helmet_a"]  # stray: not in the rig; tb3_9: not in QTM
YAW = math.radians(30.0)


def occluded(k: int) -> bool:
    return k % 40 in (10, 11, 12)


def moving(k: int, t: float) -> list[Pose | None]:
    """stray still; tb3_1 along +x at 10 mm a frame, heading 30 deg, a little tilted, occluded
    in frames 10..12 of every 40; helmet_a at the origin."""
    r1 = None if occluded(k) else Pose(1000.0 + 10.0 * (k % 1000), 2000.0, 50.0, YAW, 0.05)
    return [Pose(5.0, 5.0), r1, Pose(0.0, 0.0)]


def _rig(tmp_path: Path, text: str = RIG) -> Path:
    path = tmp_path / "rig.toml"
    path.write_text(text)
    return path


class Sink:
    """Frames and log lines of an in-process source, thread-safe."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._frames: list[Frame] = []
        self._lines: list[tuple[float, str]] = []

    def frame(self, frame: Frame) -> None:
        with self._lock:
            self._frames.append(frame)

    def log(self, line: str) -> None:
        with self._lock:
            self._lines.append((time.monotonic(), line))

    @property
    def frames(self) -> list[Frame]:
        with self._lock:
            return list(self._frames)

    def lines(self, pattern: str = "") -> list[str]:
        return [line for _, line in self.said(pattern)]

    def said(self, pattern: str) -> list[tuple[float, str]]:
        """(monotonic time, line) of each line matching ``pattern``."""
        with self._lock:
            return [(t, line) for t, line in self._lines if re.search(pattern, line)]


def _source(
    port: int,
    rig: Rig,
    sink: Sink,
    *,
    rate_window: float = 2.0,
    backoff: tuple[float, float] = BACKOFF,
    options: dict[str, str] | None = None,
    stall: float = 2.0,
) -> QualisysSource:
    return QualisysSource(
        "127.0.0.1",
        port,
        rig,
        log=sink.log,
        options=options,
        rate_window=rate_window,
        backoff=backoff,
        stall=stall,
    )


HOUR = 3600.0  # s: a wait that close must cut short, or the test would hang on it


def _ends_by_close(source: QualisysSource) -> None:
    """``source`` was closed: its thread ends, bounded by a generous timeout (a close that only
    waited out the source's own waits, of an hour here, would not)."""
    source.close()
    wait_until(lambda: source.finished, 30.0, "the source's thread to end after close")


# --- the pure parts ---------------------------------------------------------------------------


def test_the_heading_is_read_from_qtms_column_major_matrix_through_the_real_parser(
    tmp_path: Path,
) -> None:
    rig = load_rig(_rig(tmp_path))
    tilted = Pose(1500.0, -250.0, 80.0, YAW, 0.1)
    poses = [Pose(5.0, 5.0), tilted, None]
    wire = data_packet(1_234_567, 42, [component(COMPONENT_6D, poses)])
    packet = qtm_rt.QRTPacket(wire[8:])  # qtm-rt's own parser, after the 8-byte RT header
    assert (packet.timestamp, packet.framenumber) == (1_234_567, 42)
    info, bodies = packet.get_6d()
    assert info.body_count == 3
    matrices = [(position, rot.matrix) for position, rot in bodies]
    frame = qtm_frame(rig, body_slots(rig, QTM_BODIES), 7, 0.5, packet.framenumber, matrices)
    assert (frame.seq, frame.stamp, frame.mocap_frame) == (7, 0.5, 42)
    r1, t1, r9 = frame.bodies
    assert (r1.id, r1.valid) == ("r1", True)
    assert (r1.x, r1.y) == pytest.approx((2.5, -0.25))  # mm -> m, then the rig's +1 m offset
    assert r1.yaw == pytest.approx(YAW, abs=1e-6)
    assert (t1.id, t1.kind, t1.valid) == ("t1", "target", False)  # QTM's third body is NaN
    assert (r9.id, r9.valid) == ("r9", False)  # not among QTM's bodies at all
    euler = qtm_rt.QRTPacket(data_packet(0, 1, [component(COMPONENT_6D_EULER, poses)])[8:])
    _, euler_bodies = euler.get_6d_euler()  # the emulator's other component parses too
    assert euler_bodies[1][1].a3 == pytest.approx(30.0, abs=1e-4)  # degrees
    transposed = [rotation(tilted)[3 * (i % 3) + i // 3] for i in range(9)]
    assert matrix_yaw(transposed) == pytest.approx(-YAW, abs=0.02)  # row-major would be wrong


def test_the_6d_parameters_give_the_body_names_in_data_order() -> None:
    assert body_names(parameters_xml(QTM_BODIES).encode()) == QTM_BODIES
    assert body_names("<QTM_Parameters_Ver_1.25><The_6D/></QTM_Parameters_Ver_1.25>") == []
    with pytest.raises(ValueError, match="not XML"):
        body_names(b"<QTM_Parameters_Ver_1.25><The_6D>")
    with pytest.raises(ValueError, match="without a The_6D"):
        body_names("<QTM_Parameters_Ver_1.25><General/></QTM_Parameters_Ver_1.25>")


def test_addresses_and_stream_rates() -> None:
    assert parse_address("qtm.lab") == ("qtm.lab", 22223)
    assert parse_address("10.0.0.5:4000") == ("10.0.0.5", 4000)
    assert parse_address("[fe80::1]:22224") == ("fe80::1", 22224)
    assert parse_address("fe80::1") == ("fe80::1", 22223)
    for bad in ("qtm:0", "qtm:99999", "qtm:x", ":22223", "[::1"):
        with pytest.raises(QualisysError):
            parse_address(bad)
    assert stream_rate("Frequency:50") == "frequency:50"
    assert stream_rate("allframes") == "allframes"
    for bad in ("allframes:2", "frequency", "frequency:0", "sometimes"):
        with pytest.raises(QualisysError):
            stream_rate(bad)


def test_stamps_follow_qtm_and_never_go_back_across_a_reconnect() -> None:
    clock = MocapClock()
    assert clock.stamp(5_000_000, now=100.0) == 0.0
    assert clock.stamp(5_010_000, now=100.3) == pytest.approx(0.01)  # QTM's clock, not ours
    clock.resync()  # reconnected: QTM restarted its measurement at 0
    assert clock.stamp(0, now=101.3) == pytest.approx(1.01)  # + the bridge's 1 s in between
    assert clock.stamp(20_000, now=101.31) == pytest.approx(1.03)
    assert clock.stamp(10_000, now=101.32) == pytest.approx(1.04)  # went back: our clock


def test_the_rate_monitor_warns_per_window_outside_the_band(tmp_path: Path) -> None:
    rig = load_rig(_rig(tmp_path))  # 50 Hz +- 25 %
    lines: list[str] = []
    ok, slow = RateMonitor(rig, "a", lines.append, 1.0), RateMonitor(rig, "b", lines.append, 1.0)
    for k in range(201):
        ok.tick(k / 50.0)
        if k % 2 == 0:
            slow.tick(k / 50.0)  # 25 Hz
    assert (ok.warnings, slow.warnings) == (0, 4)  # 4 s, 1 s windows
    assert lines[0] == "b: 25.0 Hz, outside 50 Hz +- 25 %"


def test_a_rig_in_metres_and_unknown_options_are_refused(tmp_path: Path) -> None:
    metres = load_rig(_rig(tmp_path, RIG.replace('units = "mm"', 'units = "m"')))
    with pytest.raises(QualisysError, match="millimetres"):
        QualisysSource("127.0.0.1", 1, metres)
    with pytest.raises(QualisysError, match="unknown --mocap-option hostname"):
        QualisysSource("127.0.0.1", 1, load_rig(_rig(tmp_path)), options={"hostname": "x"})


# --- the source against the emulator, in this process ----------------------------------------


def test_the_source_marks_occluded_bodies_and_reconnects_by_itself(tmp_path: Path) -> None:
    rig, sink = load_rig(_rig(tmp_path)), Sink()
    with (
        QtmEmulator(QTM_BODIES, moving, rate=50.0) as emu,
        _source(emu.port, rig, sink, stall=HOUR) as src,
    ):
        src.start(sink.frame)
        wait_until(lambda: len(sink.frames) >= 50, 10.0, "50 frames")
        emu.drop()
        before = len(sink.frames)
        wait_until(
            lambda: emu.connections >= 2 and len(sink.frames) >= before + 50,
            10.0,
            "50 frames after the reconnect",
        )
        _ends_by_close(src)  # on a live connection, its stall check an hour away
    frames = sink.frames
    assert [f.seq for f in frames] == list(range(len(frames)))
    numbers = [f.mocap_frame for f in frames]
    assert all(b > a for a, b in itertools.pairwise(numbers))
    gaps = [b - a for a, b in itertools.pairwise(numbers)]
    assert max(gaps) > 1  # the frames missed
    stamps = [f.stamp for f in frames]
    assert all(b > a for a, b in itertools.pairwise(stamps))
    # Within each connection the stamps are QTM's clock; across the reconnect, the bridge's
    # own time between the two frames, which includes the wait before the next attempt.
    cut = gaps.index(max(gaps)) + 1
    for part in (frames[:cut], frames[cut:]):
        steps = [
            (b.stamp - a.stamp, (b.mocap_frame - a.mocap_frame) / 50.0)
            for a, b in itertools.pairwise(part)
        ]
        assert [s for s, _ in steps] == pytest.approx([q for _, q in steps], abs=1e-9)
    assert stamps[cut] - stamps[cut - 1] >= BACKOFF[0]
    for f in frames:
        r1, t1, r9 = f.bodies
        assert r1.valid is not occluded(f.mocap_frame), f.mocap_frame
        if r1.valid:
            assert r1.x == pytest.approx(1.0 + (1000.0 + 10.0 * (f.mocap_frame % 1000)) / 1000)
            assert r1.yaw == pytest.approx(YAW, abs=1e-5)
        assert (t1.valid, r9.valid) == (True, False)
    assert sum(occluded(n) for n in numbers) >= 3
    assert src.dropped == 0
    assert emu.received("streamframes allframes 6d")
    assert emu.received("version 1.25")
    assert sink.lines("lost the connection to QTM")
    assert len(sink.lines("not in QTM's 6DOF bodies, sent valid=false: tb3_9$")) == 2  # a connect
    assert len(sink.lines("ignoring QTM bodies not in the rig: stray$")) == 2


def test_malformed_packets_are_counted_and_skipped(tmp_path: Path) -> None:
    rig, sink = load_rig(_rig(tmp_path)), Sink()
    with QtmEmulator(QTM_BODIES, moving, rate=50.0) as emu, _source(emu.port, rig, sink) as src:
        src.start(sink.frame)
        wait_until(lambda: len(sink.frames) >= 5, 10.0, "5 frames")
        bad = emu.current_frame() + 10
        emu.corrupt(bad, "truncate")  # qtm-rt reads the header; the 6D bodies are short
        wait_until(
            lambda: any(f.mocap_frame > bad + 5 for f in sink.frames),
            10.0,
            "frames after the truncated one",
        )
        assert (src.dropped, emu.connections) == (1, 1)  # skipped; the same connection goes on
        worse = emu.current_frame() + 10
        emu.corrupt(worse, "bad-type")  # qtm-rt's receiver itself fails: it drops the link
        wait_until(
            lambda: any(f.mocap_frame > worse + 5 for f in sink.frames),
            10.0,
            "frames after the reconnect",
        )
    numbers = {f.mocap_frame for f in sink.frames}
    assert {bad - 1, bad + 1} <= numbers
    assert bad not in numbers
    assert worse not in numbers
    assert [f.seq for f in sink.frames] == list(range(len(sink.frames)))
    assert src.dropped == 2
    assert emu.connections == 2
    assert sink.lines(
        "dropped a malformed packet \\(1 so far\\): frame \\d+: unpack_from"
    )  # at most
    assert sink.lines("lost the connection to QTM.*99 is not a valid")  # a line a second


def test_a_stream_that_stops_on_a_live_connection_is_said_once(tmp_path: Path) -> None:
    rig, sink = load_rig(_rig(tmp_path)), Sink()
    with (
        QtmEmulator(QTM_BODIES, moving, rate=50.0) as emu,
        _source(emu.port, rig, sink, stall=0.3) as src,
    ):
        src.start(sink.frame)
        wait_until(lambda: len(sink.frames) >= 5, 10.0, "5 frames")
        emu.holding = True  # QTM stopped measuring; the connection stays
        wait_until(lambda: bool(sink.lines("no frame from")), 10.0, "the stall line")
        held = len(sink.frames)
        emu.holding = False
        wait_until(lambda: len(sink.frames) >= held + 5, 10.0, "frames again")
    assert len(sink.lines(r"no frame from 127.0.0.1:\d+ \(attempt 1\) for \d+\.\d s")) == 1
    assert emu.connections == 1


def test_a_rate_outside_the_band_warns_and_one_inside_does_not(tmp_path: Path) -> None:
    rig = load_rig(_rig(tmp_path))  # 50 Hz +- 25 %
    inside, outside = Sink(), Sink()
    with (
        QtmEmulator(QTM_BODIES, moving, rate=50.0) as emu,
        _source(emu.port, rig, inside, rate_window=1.0) as a,
        _source(emu.port, rig, outside, rate_window=1.0, options={"frames": "frequency:25"}) as b,
    ):
        a.start(inside.frame)
        b.start(outside.frame)
        wait_until(lambda: len(outside.lines("Hz, outside")) >= 2, 10.0, "two rate warnings")
        wait_until(lambda: len(inside.frames) >= 130, 10.0, "2.6 s of frames at 50 Hz")
    assert emu.received("streamframes frequency:25 6d")
    assert (a.rate_warnings, b.rate_warnings) == (0, len(outside.lines("Hz, outside")))
    assert inside.lines("Hz, outside") == []
    assert re.search(r": 2\d\.\d Hz, outside 50 Hz \+- 25 %$", outside.lines("outside")[0])


def test_an_unreachable_qtm_is_retried_with_backoff_until_it_answers(tmp_path: Path) -> None:
    rig, sink = load_rig(_rig(tmp_path)), Sink()
    port = free_port()
    with _source(port, rig, sink, backoff=(0.1, 0.4), stall=HOUR) as src:
        src.start(sink.frame)
        wait_until(lambda: len(sink.lines("cannot connect")) >= 4, 10.0, "4 failed attempts")
        with QtmEmulator(QTM_BODIES, moving, rate=50.0, port=port):
            wait_until(lambda: len(sink.frames) >= 10, 10.0, "frames once QTM is up")
            _ends_by_close(src)  # streaming, its stall check an hour away
    failed = sink.said(r"cannot connect to QTM at 127.0.0.1:\d+ \(attempt \d\): .+; next attempt")
    waits = [float(re.findall(r"in ([\d.]+) s$", line)[0]) for _, line in failed]
    assert waits[:4] == [0.1, 0.2, 0.4, 0.4]
    gaps = [b - a for (a, _), (b, _) in itertools.pairwise(failed[:4])]
    # waited, not only said: each next attempt came at least the wait after the line said it
    # (how much later is fleet bench qualisys's backoff_overshoot_ms)
    assert all(gap >= wait - 1e-3 for gap, wait in zip(gaps, waits, strict=False))
    waiting = Sink()
    with _source(free_port(), rig, waiting, backoff=(HOUR, HOUR)) as idle:
        idle.start(waiting.frame)
        wait_until(lambda: bool(waiting.lines(f"next attempt in {HOUR:g} s")), 10.0, "a wait")
        _ends_by_close(idle)  # in the middle of an hour's wait


# --- the bridge process, to an agent ----------------------------------------------------------

LAB_RIG = """
name = "qtm-lab"
rate = 20.0
[transform]
units = "mm"
[[bodies]]
name = "tb3_1"
id = "r1"
[[bodies]]
name = "tb3_2"
id = "r2"
[[bodies]]
name = "tb3_3"
id = "r3"
[[bodies]]
name = "helmet_a"
id = "t1"
kind = "target"
"""


def lab_motion(k: int, t: float) -> list[Pose | None]:
    """SCENARIO's robots at their start poses, r2 occluded in frames 20..24 of every 40, the
    target drifting along +x."""
    r2 = None if k % 40 in range(20, 25) else Pose(-1000.0, 1700.0, 0.0, -0.5)
    return [
        Pose(2000.0, 0.0, 0.0, 1.57),
        r2,
        Pose(-1000.0, -1700.0, 0.0, 0.5),
        Pose(5.0 * (k % 400), 0.0, 1700.0),
    ]


def test_the_bridge_streams_qtm_to_an_agent_through_a_disconnect(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, tmp_path: Path
) -> None:
    scenario = tmp_path / "bridge.toml"
    scenario.write_text(SCENARIO)
    rig = _rig(tmp_path, LAB_RIG)
    names = ["tb3_1", "tb3_2", "tb3_3", "helmet_a"]
    with (
        Recorder(bus, keys.frame(fleet_name)) as mocap,
        Recorder(bus, keys.cmd(fleet_name, "r1")) as cmds,
        QtmEmulator(names, lab_motion, rate=20.0) as emu,
    ):
        agent = spawn(
            ["-m", "robot_agent", str(scenario), "--robot", "r1", *child_args(router, fleet_name)]
        )
        bridge = spawn(
            [
                "-m",
                "mocap_bridge",
                "--source",
                "qualisys",
                f"127.0.0.1:{emu.port}",
                "--rig",
                str(rig),
                "--no-guards",  # an agent without a guard
                *child_args(router, fleet_name),
            ]
        )
        wait_until(lambda: len(mocap) >= 30, 20.0, "30 frames from QTM")
        emu.drop()
        wait_until(lambda: emu.connections >= 2, 10.0, "the bridge's reconnect")
        after = len(mocap)
        wait_until(lambda: len(mocap) >= after + 30, 10.0, "30 frames after the reconnect")
        last = mocap.decoded(Frame)[-1].seq
        wait_until(
            lambda: any(c.frame_seq >= last for c in cmds.decoded(Command)),
            10.0,
            "the agent's command for a frame after the reconnect",
        )
        assert bridge.stop() == 0
        assert agent.stop() == 0
    frames = mocap.decoded(Frame)
    seqs = [f.seq for f in frames]
    assert seqs == sorted(set(seqs))
    assert seqs[-1] - seqs[0] == len(seqs) - 1
    numbers = [f.mocap_frame for f in frames]
    assert all(b > a for a, b in itertools.pairwise(numbers))
    gaps = [b - a for a, b in itertools.pairwise(numbers)]
    assert max(gaps) > 1  # QTM went on while the bridge reconnected
    resumed = seqs[gaps.index(max(gaps)) + 1 :]  # the frames after the reconnect
    for f in frames:
        assert [b.id for b in f.bodies] == ["r1", "r2", "r3", "t1"]
        assert f.bodies[1].valid is not (f.mocap_frame % 40 in range(20, 25))
        assert f.bodies[0].yaw == pytest.approx(1.57, abs=1e-5)
    assert any(not f.bodies[1].valid for f in frames)
    answered = {c.frame_seq for c in cmds.decoded(Command)}
    # The agent acts on the newest frame, before the reconnect and after it. How many it skips
    # under load is a figure of the machine (fleet bench transport), not asserted here.
    before = set(seqs) - set(resumed)
    assert answered & before
    assert answered & set(resumed)
    # Steering on every frame r1 is active in (before the bridge has heard r1's token, a
    # frame leaves it out, and the agent answers "inactive": zero, with that frame's seq).
    by_seq = {f.seq: f for f in frames}
    driven = [
        c
        for c in cmds.decoded(Command)
        if c.frame_seq in by_seq
        and (by_seq[c.frame_seq].active is None or "r1" in (by_seq[c.frame_seq].active or []))
    ]
    assert driven
    assert all(c.w != 0.0 for c in driven)  # steering
    out = bridge.output()
    assert "lost the connection to QTM" in out
    assert "forwarded" in out
    assert emu.received("streamframes stop")  # said goodbye on SIGINT


def _one_line_exit_2(child: Spawned, expected: str) -> None:
    assert child.wait(20.0) == 2
    lines = child.output().strip().splitlines()
    assert len(lines) == 1, lines
    assert expected in lines[0]


def test_bad_qualisys_flags_and_rigs_are_one_line_and_exit_2(
    spawn: Spawn, router: str, fleet_name: str, tmp_path: Path
) -> None:
    good = _rig(tmp_path)
    metres = tmp_path / "metres.toml"
    metres.write_text(RIG.replace('units = "mm"', 'units = "m"'))
    broken = tmp_path / "broken.toml"
    broken.write_text(RIG.replace("rate = 50.0", "rate = -1.0"))
    base = ["-m", "mocap_bridge", *child_args(router, fleet_name), "--source", "qualisys"]
    cases = [
        (["127.0.0.1"], "needs a HOST[:PORT] (the QTM computer) and --rig FILE"),
        (["127.0.0.1:99999", "--rig", str(good)], "bad port in '127.0.0.1:99999'"),
        (["127.0.0.1", "--rig", str(metres)], "QTM streams millimetres"),
        (["127.0.0.1", "--rig", str(broken)], "rate must be > 0"),
        (["127.0.0.1", "--rig", str(good), "--mocap-option", "frames=often"], "frames='often'"),
    ]
    children = [(spawn([*base, *args]), expected) for args, expected in cases]
    for child, expected in children:
        _one_line_exit_2(child, expected)


def test_the_bridge_retries_an_unreachable_qtm_and_stops_promptly(
    spawn: Spawn, router: str, fleet_name: str, tmp_path: Path
) -> None:
    bridge = spawn(
        [
            "-m",
            "mocap_bridge",
            "--source",
            "qualisys",
            f"127.0.0.1:{free_port()}",
            "--rig",
            str(_rig(tmp_path)),
            *child_args(router, fleet_name),
        ]
    )
    wait_until(
        lambda: bridge.output().count("cannot connect to QTM") >= 2, 20.0, "two failed attempts"
    )
    # it stops on SIGTERM in the middle of a wait (how fast: fleet bench qualisys)
    assert bridge.stop(signal.SIGTERM, timeout=60.0) == 0
    attempt_2 = r"cannot connect to QTM at 127.0.0.1:\d+ \(attempt 2\): .+; next attempt in 1 s"
    assert re.search(attempt_2, bridge.output())


def test_a_y_up_qtm_stream_through_a_y_up_rig_gives_the_labs_frame(tmp_path: Path) -> None:
    """The emulator streams the moving body in a Y-up frame (mocap x, y, z = lab x, z, -y); the
    rig's ``y_axis = "-z"``, ``up_axis = "y"`` brings back the lab's positions and heading."""
    text = RIG.replace('units = "mm"', 'units = "mm"\nx_axis = "x"\ny_axis = "-z"\nup_axis = "y"')
    rig = load_rig(_rig(tmp_path, text))
    sink = Sink()
    with (
        QtmEmulator(QTM_BODIES, moving, rate=50.0, axes=Y_UP) as emu,
        _source(emu.port, rig, sink) as src,
    ):
        src.start(sink.frame)
        wait_until(lambda: len(sink.frames) >= 10, 10.0, "10 frames")
    r1 = next(b for f in sink.frames for b in f.bodies if b.id == "r1" and b.valid)
    assert r1.y == pytest.approx(2.0, abs=1e-3)  # lab y = 2000 mm, streamed as mocap -z
    assert 2.0 <= r1.x <= 12.0  # lab x 1000 mm + 10 mm a frame, plus the rig's offset of 1 m
    assert r1.yaw == pytest.approx(YAW, abs=0.02)  # about mocap y, the tilt aside

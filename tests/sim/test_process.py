"""fleet-sim over real Zenoh: a router in the test process, the simulator as a child process."""

from __future__ import annotations

import itertools
import math
import signal
import threading
import time
from collections.abc import Iterator
from contextlib import ExitStack
from pathlib import Path

import msgspec
import pytest
import zenoh

from fleet.config.loader import decode_scenario
from fleet.control.unicycle import Pose, integrate
from fleet.node.zsession import child_args
from fleet.wire import keys
from fleet.wire.messages import ENCODING, Command, Frame, encode
from sim.process import CommandSink, SimStats
from sim.world import SimWorld
from tests.conftest import Recorder, Spawn, Spawned, wait_until

RATE = 20.0  # Hz
SPEED = 4.0
SUBSTEPS = 4
DT = 1.0 / (RATE * SUBSTEPS)  # s of sim time per integration step

SCENARIO = """
name = "sim-test"
duration = {duration}
rate = {rate}

[control]
d = 1.0
v_max = 0.26
w_max = 1.82

[[robots]]
id = "r1"
pose = [2.0, 0.0, 1.5707963267948966]
[[robots]]
id = "r2"
pose = [-1.0, 1.7, -0.5]
[[robots]]
id = "r3"
pose = [-1.0, -1.7, 0.5]

[[targets]]
id = "t1"
path = [[0.0, 0.0, 0.0], [{duration}, 0.2, 0.1]]
"""
ROBOTS = ("r1", "r2", "r3")


def _scenario(tmp_path: Path, duration: float) -> Path:
    path = tmp_path / f"sim-{duration:g}.toml"
    path.write_text(SCENARIO.format(duration=duration, rate=RATE))
    return path


def _sim(spawn: Spawn, scenario: Path, router: str, fleet: str, *extra: str) -> Spawned:
    return spawn(
        ["-m", "sim", str(scenario), "--speed", str(SPEED), *extra, *child_args(router, fleet)]
    )


def _pose(frame: Frame, robot: str) -> Pose:
    body = next(b for b in frame.bodies if b.id == robot)
    return Pose(body.x, body.y, body.yaw)


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


@pytest.fixture
def alive_tokens() -> Iterator[ExitStack]:
    """Declare liveliness tokens with ``stack.enter_context(...)``; undeclared at teardown."""
    with ExitStack() as stack:
        yield stack


def _declare_alive(stack: ExitStack, bus: zenoh.Session, fleet: str, robot: str) -> None:
    stack.enter_context(bus.liveliness().declare_token(keys.alive(fleet, robot)))


def test_publishes_every_frame_at_the_scenario_rate_then_exits(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, tmp_path: Path
) -> None:
    with Recorder(bus, keys.truth(fleet_name)) as truth:
        sim = _sim(spawn, _scenario(tmp_path, 2.0), router, fleet_name)
        assert sim.wait(20.0) == 0
        wait_until(lambda: len(truth) > 0 and truth.decoded(Frame)[-1].seq == 39, 5.0, "seq 39")
        frames = truth.decoded(Frame)
        encodings = {s.encoding for s in truth.samples()}
    seqs = [f.seq for f in frames]
    assert seqs == sorted(set(seqs)), "seq strictly increasing"
    assert len(frames) >= 38, f"lost frames: {sorted(set(range(40)) - set(seqs))}"
    assert encodings == {ENCODING}
    for f in frames:
        assert f.stamp == f.seq / RATE
        assert [(b.id, b.kind) for b in f.bodies] == [(r, "robot") for r in ROBOTS] + [
            ("t1", "target")
        ]
    # each frame sent after the one before it, by the sim's own clock; how often (one every
    # 1 / (rate * speed) s) is fleet bench timing's sim frame_period_ms
    assert all(b.sent > a.sent for a, b in itertools.pairwise(frames))
    # the target moves along its path; nothing commanded, so the robots stand still
    assert frames[-1].bodies[3].x == pytest.approx(0.2 * frames[-1].stamp / 2.0)
    assert all(f.bodies[:3] == frames[0].bodies[:3] for f in frames)
    assert "published 40 frames" in sim.output()


def test_a_command_moves_the_robot_as_integrate_predicts_until_it_times_out(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, tmp_path: Path
) -> None:
    v, w, timeout = 0.2, 0.5, 0.5
    with Recorder(bus, keys.truth(fleet_name)) as truth:
        sim = _sim(
            spawn, _scenario(tmp_path, 3.0), router, fleet_name, "--cmd-timeout", str(timeout)
        )
        wait_until(lambda: len(truth) >= 3, 10.0, "three frames")
        first = truth.decoded(Frame)[-1]
        command = Command(seq=0, stamp=first.stamp, frame_seq=first.seq, v=v, w=w, sent=time.time())
        bus.put(keys.base(fleet_name, "r1"), encode(command), encoding=zenoh.Encoding(ENCODING))
        assert sim.wait(20.0) == 0
        wait_until(lambda: truth.decoded(Frame)[-1].seq == 59, 5.0, "the last frame")
        frames = truth.decoded(Frame)
    start = _pose(frames[0], "r1")
    assert _pose(first, "r1") == start
    final = _pose(frames[-1], "r1")
    # every frame lies on the arc of (v, w) from the start, at tau = turned angle / w
    for f in frames:
        tau = _wrap(_pose(f, "r1").theta - start.theta) / w
        expected = integrate(start, v, w, tau)
        assert _pose(f, "r1")[:2] == pytest.approx(expected[:2], abs=1e-9), f.seq
    # held for the steps starting within the timeout of its arrival, then stopped
    held = _wrap(final.theta - start.theta) / w
    assert timeout - 1e-9 <= held <= timeout + DT + 1e-9
    moving = [f.seq for f in frames if _pose(f, "r1") != start]
    stopped = [f for f in frames if f.seq > moving[0] + (timeout + 2 * DT) * RATE]
    assert len(stopped) > 20
    # while it moves, it turns w / rate per frame: the sim integrates 1 / rate s between frames
    turned = [_pose(b, "r1").theta - _pose(a, "r1").theta for a, b in itertools.pairwise(frames)]
    full = [d for d in turned if d != 0.0][1:-1]  # leave out the partial first and last frames
    assert len(full) >= timeout * RATE - 2
    assert full == pytest.approx([w / RATE] * len(full), abs=1e-9)
    assert all(_pose(f, "r1") == final for f in stopped)
    assert all(f.bodies[1:3] == frames[0].bodies[1:3] for f in frames)  # r2, r3 untouched
    out = sim.output()
    assert "received 1 commands" in out
    assert "stopped 1 robots by timeout" in out


def test_malformed_commands_are_dropped_and_the_sim_carries_on(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, tmp_path: Path
) -> None:
    key = keys.base(fleet_name, "r1")
    with Recorder(bus, keys.truth(fleet_name)) as truth:
        sim = _sim(spawn, _scenario(tmp_path, 2.0), router, fleet_name)
        wait_until(lambda: len(truth) >= 2, 10.0, "two frames")
        bus.put(key, b"\xc1 not msgpack")
        bad_type = {"seq": 0, "stamp": 0.0, "frame_seq": 0, "v": "fast", "w": 0.0}
        bus.put(key, msgspec.msgpack.encode(bad_type))
        bus.put(keys.base(fleet_name, "r9"), encode(Command(seq=0, stamp=0, frame_seq=0, v=1, w=0)))
        bus.put(key, encode(Command(seq=1, stamp=0.0, frame_seq=0, v=0.2, w=0.0)))
        start = _pose(truth.decoded(Frame)[0], "r1")
        wait_until(
            lambda: _pose(truth.decoded(Frame)[-1], "r1") != start, 5.0, "r1 to move after the junk"
        )
        assert sim.wait(20.0) == 0
    out = sim.output()
    assert "dropped 2 malformed" in out
    assert "ignored 1 for unknown robots" in out
    assert "received 1 commands" in out


@pytest.mark.parametrize(
    ("extra", "moves", "ignored"),
    [((), "base", "cmd"), (("--input", "cmd"), "cmd", "base")],
    ids=["default-base", "input-cmd"],
)
def test_the_robots_move_under_the_chosen_input_only(
    spawn: Spawn,
    router: str,
    bus: zenoh.Session,
    fleet_name: str,
    tmp_path: Path,
    extra: tuple[str, ...],
    moves: str,
    ignored: str,
) -> None:
    """The guards' base by default (as on the hardware); the agents' cmd with ``--input cmd``:
    r1 gets a command on the chosen key, r2 on the other; only r1 moves."""
    key = {"base": keys.base, "cmd": keys.cmd}
    with Recorder(bus, keys.truth(fleet_name)) as truth:
        sim = _sim(spawn, _scenario(tmp_path, 2.0), router, fleet_name, *extra)
        wait_until(lambda: len(truth) >= 2, 10.0, "two frames")
        command = encode(Command(seq=0, stamp=0.0, frame_seq=0, v=0.2, w=0.0))
        bus.put(key[moves](fleet_name, "r1"), command, encoding=zenoh.Encoding(ENCODING))
        bus.put(key[ignored](fleet_name, "r2"), command, encoding=zenoh.Encoding(ENCODING))
        assert sim.wait(20.0) == 0
        wait_until(lambda: truth.decoded(Frame)[-1].seq == 39, 5.0, "the last frame")
        first, last = truth.decoded(Frame)[0], truth.decoded(Frame)[-1]
    assert _pose(last, "r1") != _pose(first, "r1")
    assert _pose(last, "r2") == _pose(first, "r2")
    assert f"robots/*/{moves}" in sim.output()
    assert "received 1 commands" in sim.output()


def test_start_when_alive_waits_for_every_agents_token(
    spawn: Spawn,
    router: str,
    bus: zenoh.Session,
    fleet_name: str,
    tmp_path: Path,
    alive_tokens: ExitStack,
) -> None:
    for robot in ("r1", "r2"):
        _declare_alive(alive_tokens, bus, fleet_name, robot)
    with Recorder(bus, keys.truth(fleet_name)) as truth:
        sim = _sim(spawn, _scenario(tmp_path, 1.0), router, fleet_name, "--start-when-alive")
        wait_until(lambda: "2/3 agents alive, missing: r3" in sim.output(), 10.0, "a wait for r3")
        declared = time.time()
        _declare_alive(alive_tokens, bus, fleet_name, "r3")
        assert sim.wait(20.0) == 0
        wait_until(lambda: len(truth) > 0 and truth.decoded(Frame)[-1].seq == 19, 5.0, "seq 19")
        frames = truth.decoded(Frame)
    assert [f.seq for f in frames] == list(range(20))  # every subscription was up beforehand
    assert all(f.sent >= declared for f in frames)


def test_start_when_alive_gives_up_naming_the_missing_agents(
    spawn: Spawn,
    router: str,
    bus: zenoh.Session,
    fleet_name: str,
    tmp_path: Path,
    alive_tokens: ExitStack,
) -> None:
    _declare_alive(alive_tokens, bus, fleet_name, "r2")
    with Recorder(bus, keys.truth(fleet_name)) as truth:
        sim = _sim(
            spawn,
            _scenario(tmp_path, 1.0),
            router,
            fleet_name,
            "--start-when-alive",
            "--alive-timeout",
            "0.5",
        )
        assert sim.wait(20.0) == 3
        assert len(truth) == 0
    last = sim.output().strip().splitlines()[-1]
    assert "r1, r3" in last
    assert "r2" not in last


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_the_sim_cleanly(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, tmp_path: Path, signum: int
) -> None:
    with Recorder(bus, keys.truth(fleet_name)) as truth:
        sim = _sim(spawn, _scenario(tmp_path, 60.0), router, fleet_name)
        wait_until(lambda: len(truth) >= 2, 10.0, "two frames")
        assert sim.stop(signum) == 0
    assert "published" in sim.output().strip().splitlines()[-1]


def test_a_bad_scenario_is_one_line_and_exit_2(
    spawn: Spawn, router: str, fleet_name: str, tmp_path: Path
) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(SCENARIO.format(duration=2.0, rate=-1.0))
    sim = _sim(spawn, bad, router, fleet_name)
    assert sim.wait(20.0) == 2
    lines = sim.output().strip().splitlines()
    assert len(lines) == 1
    assert "bad.toml: rate: must be > 0" in lines[0]


PRODUCED = 10  # the frame the unit tests' sinks have produced: their commands are not ahead


def _sink() -> CommandSink:
    scenario = decode_scenario(SCENARIO.format(duration=1.0, rate=20.0), "s.toml", [])
    sink = CommandSink(SimWorld.from_scenario(scenario, 0.5), threading.Lock(), SimStats())
    sink.produced(PRODUCED, PRODUCED / 20.0)
    return sink


def test_the_frame_wait_returns_once_every_active_agent_answered() -> None:
    sink = _sink()
    assert sink.wait_for(3, timeout=0.0)  # nobody active yet: nothing to wait for
    sink.answered("r1", 2)
    assert not sink.wait_for(3, timeout=0.05)  # r1 is active and has not answered frame 3
    done: list[bool] = []
    holder = threading.Thread(target=lambda: done.append(sink.wait_for(3, timeout=60.0)))
    holder.start()
    wait_until(lambda: sink._waiting == 3, 5.0, "the sim holding frame 3")
    sink.answered("r2", 3)  # not the one it waits for
    sink.answered("r1", 1)  # r1, but an older frame
    assert holder.is_alive()  # still held: r1 has not answered frame 3
    sink.answered("r1", 3)
    holder.join(30.0)
    assert done == [True]  # released by the answer, long before its 60 s timeout


def test_the_first_frame_waits_for_every_expected_robot_until_it_answers() -> None:
    """Before frame 0 the agents send only stops without a frame, which are no answers: the
    sim expects every robot, so frame 0 is integrated once each answered it, as in lockstep;
    a robot that never answers stops being waited for after ``active`` s."""
    sink = _sink()
    sink.take(keys.base("f", "r1"), Command(seq=0, stamp=0.0, frame_seq=-1, v=0.0, w=0.0))
    assert sink.wait_for(0, timeout=0.0)  # a stop without a frame is no answer
    sink.expect(ROBOTS)
    assert not sink.wait_for(0, timeout=0.02, active=0.5)
    sink.answered("r1", 0)
    sink.answered("r2", 0)
    assert not sink.wait_for(0, timeout=0.02, active=0.5)  # r3 is still expected
    sink.answered("r3", 0)
    assert sink.wait_for(0, timeout=0.0, active=0.5)
    quiet = _sink()
    quiet.expect(ROBOTS)
    time.sleep(0.06)
    assert quiet.wait_for(0, timeout=0.0, active=0.05)  # nobody answered in time: not waited


def test_an_agent_that_went_quiet_is_not_waited_for() -> None:
    sink = _sink()
    sink.answered("r1", 0)
    time.sleep(0.06)
    assert sink.wait_for(5, timeout=0.0, active=0.05)


def test_a_stop_caused_by_the_sims_own_pause_is_not_applied() -> None:
    sink = _sink()
    sink.answered("r1", 3)
    sink.answered("r2", 2)  # r2 is late: the sim holds frame 3 for it
    assert not sink._pause_stop("r1")  # nothing is held yet: a stop is a stop
    holder = threading.Thread(target=sink.wait_for, args=(3, 5.0))
    holder.start()
    wait_until(lambda: sink._waiting == 3, 5.0, "the sim holding frame 3")
    assert sink._pause_stop("r1")  # r1 answered frame 3 and went stale during the hold
    assert not sink._pause_stop("r2")  # r2 has not answered: its stop counts
    sink.answered("r2", 3)
    holder.join(5.0)
    assert not sink._pause_stop("r1")


def test_a_stop_while_the_sim_integrates_the_frame_it_held_is_not_applied() -> None:
    """With the frames held (``published``), the sim may still be integrating frame 3 after
    the wait when an agent that answered 3 goes stale: its stop is the sim's own doing. One
    from an agent that has not answered the newest frame is a stop."""
    sink = _sink()
    sink.published(3)
    sink.answered("r1", 3)
    sink.answered("r2", 2)
    assert sink._pause_stop("r1")
    assert not sink._pause_stop("r2")
    sink.published(4)  # frame 4 went out: r1 has not answered it, its stop counts
    assert not sink._pause_stop("r1")


def _cmd(frame_seq: int, v: float = 0.2, w: float = 0.5) -> Command:
    return Command(seq=0, stamp=0.0, frame_seq=frame_seq, v=v, w=w)


R1 = keys.base("f", "r1")


def _held_v(world: SimWorld, robot: str = "r1") -> float | None:
    held = world.held(robot)
    return None if held is None else held.v


def _world_sink(cmd_timeout: float = 0.5) -> tuple[CommandSink, SimWorld, SimStats]:
    scenario = decode_scenario(SCENARIO.format(duration=1.0, rate=20.0), "s.toml", [])
    world = SimWorld.from_scenario(scenario, cmd_timeout)
    stats = SimStats()
    sink = CommandSink(world, threading.Lock(), stats)
    sink.produced(PRODUCED, PRODUCED / 20.0)
    return sink, world, stats


def test_a_guards_repeat_renews_the_hold_in_one_integration_run() -> None:
    """The guard repeats its newest command as a heartbeat: the robot goes on in the same
    run, so its pose is one exact integration from where the command was first taken, to the
    last bit, and the repeat is not a second command."""
    sink, world, stats = _world_sink()
    start = world.pose("r1")
    sink.take(R1, _cmd(0))
    for n in range(1, 9):
        world.step(DT)
        if n % 2 == 0:
            sink.take(R1, _cmd(0))  # at twice the frame rate
    assert world.pose("r1") == integrate(start, 0.2, 0.5, 8 * DT)
    assert (stats.commands, stats.repeats) == (1, 4)


def test_repeats_keep_the_sims_own_timeout_from_stopping_the_robot() -> None:
    sink, world, stats = _world_sink(cmd_timeout=0.1)
    sink.take(R1, _cmd(0))
    for _ in range(16):  # 0.2 s, twice the timeout, repeated every 2 steps (0.025 s)
        world.step(DT)
        sink.take(R1, _cmd(0))
    assert world.held("r1") is not None
    assert world.timeouts == 0
    for _ in range(16):  # the repeats stop (the guard died): the sim's timeout stops it
        world.step(DT)
    assert world.held("r1") is None
    assert world.timeouts == 1
    sink.take(R1, _cmd(0))  # the same command again after the timeout is held anew
    assert world.held("r1") is not None
    assert stats.commands == 2


def test_a_command_for_an_older_frame_after_a_newer_one_is_ignored() -> None:
    sink, world, stats = _world_sink()
    sink.take(R1, _cmd(5, v=0.1))
    sink.take(R1, _cmd(4, v=0.2))  # a heartbeat of frame 4 overtaken by frame 5's command
    assert _held_v(world) == 0.1
    assert (stats.commands, stats.overtaken) == (1, 1)


def test_a_forged_frame_seq_is_refused_and_the_later_commands_still_move_the_robot() -> None:
    """One command with frame_seq 987654321 (a valid member's, passed by its guard) is ahead of
    every frame the sim produced: refused and counted, so r1's next command for frame 6 is
    held, not ignored as overtaken; a stamp ahead is refused the same way."""
    sink, world, stats = _world_sink()
    sink.take(R1, _cmd(5, v=0.1))
    sink.take(R1, _cmd(987654321, v=0.26))
    assert _held_v(world) == 0.1
    for k in (6, 7):
        sink.take(R1, _cmd(k, v=0.05 * k))
        assert _held_v(world) == pytest.approx(0.05 * k)
    sink.take(R1, Command(seq=0, stamp=1e6, frame_seq=8, v=0.2, w=0.0))  # its stamp ahead
    assert _held_v(world) == pytest.approx(0.35)
    assert (stats.commands, stats.refused, stats.overtaken) == (3, 2, 0)
    assert "2 refused ahead of the frames" in stats.summary()


def test_a_command_for_the_newest_frame_is_taken_and_one_for_the_next_refused() -> None:
    sink, world, stats = _world_sink()
    sink.take(R1, _cmd(PRODUCED + 1, v=0.1))  # the next frame is not out yet
    assert world.held("r1") is None
    sink.take(R1, Command(seq=0, stamp=PRODUCED / 20.0, frame_seq=PRODUCED, v=0.1, w=0.0))
    assert _held_v(world) == 0.1
    assert (stats.commands, stats.refused) == (1, 1)
    before = CommandSink(world, threading.Lock(), SimStats())  # no frame produced yet
    assert before.ahead(_cmd(0))
    assert not before.ahead(_cmd(-1))


def test_a_zero_ahead_of_the_frames_still_stops_the_robot_but_takes_no_place_in_order() -> None:
    sink, world, stats = _world_sink()
    sink.take(R1, _cmd(5))
    sink.take(R1, _cmd(987654321, v=0.0, w=0.0))
    assert world.held("r1") == (0.0, 0.0, 0.0)
    sink.take(R1, _cmd(6, v=0.1))  # not overtaken by the forged zero
    assert _held_v(world) == 0.1
    assert (stats.refused, stats.overtaken) == (1, 0)


def test_a_robot_whose_guard_sends_only_repeats_and_stops_is_not_waited_for() -> None:
    """Its agent answered frame 3 and died: its guard repeats, then sends zeros with
    frame_seq -1 at the frame rate. Neither is an answer, so once its answer is older than
    ``active``, the sim no longer waits for it."""
    sink, _, _ = _world_sink()
    sink.take(R1, _cmd(3))
    time.sleep(0.06)
    sink.take(R1, _cmd(3))  # the guard's repeat
    sink.take(R1, _cmd(-1, v=0.0, w=0.0))  # its zero: the agent is gone
    sink.take(R1, _cmd(-1, v=0.0, w=0.0))  # and its repeat
    assert sink.wait_for(4, timeout=0.0, active=0.05)
    sink.take(R1, _cmd(4))  # a (restarted) agent answers again: active and answered
    sink.take(keys.base("f", "r2"), _cmd(3))  # r2 is late
    assert not sink.wait_for(4, timeout=0.0, active=0.05)


def test_a_guards_zero_without_a_frame_waits_out_the_sims_pause_then_applies() -> None:
    """r1 answered frame 3, which the sim holds (or integrates): a zero with frame_seq -1 and
    its repeats are the pause's doing and are not applied; once frame 4 is out, the next
    repeat is a stop and is applied."""
    sink, world, stats = _world_sink()
    sink.published(3)
    sink.take(R1, _cmd(3))
    for _ in range(3):
        sink.take(R1, _cmd(-1, v=0.0, w=0.0))
    assert _held_v(world) == 0.2
    assert stats.pause_stops == 3
    sink.published(4)
    sink.take(R1, _cmd(-1, v=0.0, w=0.0))
    assert _held_v(world) == 0.0
    assert stats.pause_stops == 3


def test_an_estops_zero_keeps_the_frame_seq_and_is_applied_during_a_pause() -> None:
    """E-stopped, the guard sends zeros with the agent's frame_seq: a stop, even while the
    sim holds that frame; not a new answer; released, the agent's command is held again."""
    sink, world, stats = _world_sink()
    sink.published(3)
    sink.take(R1, _cmd(3))
    sink.take(R1, _cmd(3, v=0.0, w=0.0))  # e-stopped
    assert world.held("r1") == (0.0, 0.0, 0.0)
    sink.take(R1, _cmd(3, v=0.0, w=0.0))  # its heartbeat
    sink.take(R1, _cmd(3))  # released: the agent's command passes again
    assert _held_v(world) == 0.2
    assert (stats.commands, stats.repeats, stats.pause_stops) == (3, 1, 0)


def test_the_pybullet_engine_moves_a_commanded_robot_and_holds_the_others(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, tmp_path: Path
) -> None:
    pytest.importorskip("pybullet")
    v = 0.2
    with Recorder(bus, keys.truth(fleet_name)) as truth:
        sim = _sim(spawn, _scenario(tmp_path, 3.0), router, fleet_name, "--engine", "pybullet")
        wait_until(lambda: len(truth) >= 3, 15.0, "three frames")
        first = truth.decoded(Frame)[-1]
        command = Command(
            seq=0, stamp=first.stamp, frame_seq=first.seq, v=v, w=0.0, sent=time.time()
        )
        bus.put(keys.base(fleet_name, "r1"), encode(command), encoding=zenoh.Encoding(ENCODING))
        assert sim.wait(30.0) == 0
        wait_until(lambda: truth.decoded(Frame)[-1].seq == 59, 5.0, "the last frame")
        frames = truth.decoded(Frame)
    start, final = _pose(frames[0], "r1"), _pose(frames[-1], "r1")
    # r1 faces +y: it drives along y, at most v for the 0.5 s its command is held (then the
    # timeout stops it), less its acceleration and braking
    assert 0.5 * 0.5 * v < final.y - start.y < 0.5 * v + 0.02
    assert final.x == pytest.approx(start.x, abs=0.005)
    for robot in ("r2", "r3"):  # not commanded: they stay where they are, within the engine's
        # slow slide of a resting base (docs/physics.md: about 1 mm in 3 s)
        start_xy, final_xy = _pose(frames[0], robot)[:2], _pose(frames[-1], robot)[:2]
        assert final_xy == pytest.approx(start_xy, abs=3e-3)
    assert frames[-1].bodies[3].x == pytest.approx(0.2 * frames[-1].stamp / 3.0)
    assert "pybullet: 0 physics steps with a robot-robot or robot-target contact" in sim.output()

"""Process faults (docs/reliability.md): one process of a live chain killed, stopped or
restarted, and what the robots do meanwhile.

The chain is built here, not by ``fleet up`` (which ends the run when an essential process
dies): a router process, the bridge (``--source sim``), the sim moved by the guards' base
commands, one guard and one agent per robot of ``pair.toml`` (4 robots, 50 Hz, its duration
made long enough for the whole module), armed with one ``fleet go``. Every process talks over
Zenoh on loopback (peers joining through the router, as ``fleet up``'s children do). One chain
serves every test of the module; each test starts from a healthy chain (every robot active and
driving) and leaves it so. The occlusion test has a chain of its own, fed by frames the test
publishes on the bridge's ``sim`` source.

Each test prints its figures on a line that starts with ``FIGURE`` (``pytest -s``). Times are
single samples on a shared machine, and no test times the system: each waits for what must
happen with a generous bound, and checks why it happened (the reason in the first GuardState
a guard published after the fault, frame time for the bridge's active set) instead of how fast.
A window in which nothing may happen is counted in the outputs of the process watched (the
guard's zeros), and the same stream shows the drive when it comes. The figures are the
benches' (``fleet bench faults``, ``fleet bench estop``; docs/reliability.md).
"""

from __future__ import annotations

import itertools
import math
import re
import signal
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import msgspec
import pytest
import zenoh

from fleet.node.zsession import child_args, zenoh_config
from fleet.wire import keys
from fleet.wire.messages import ENCODING, Body, Command, Frame, GuardState, Telemetry, encode
from lab.live.estop import make_estop, send
from robot_agent.controller import STALE_PERIODS
from tests.conftest import Recorder, wait_until
from tests.live.procs import ROOT, Process, Processes, free_port, open_when_up, unique_fleet

PAIR = ROOT / "deploy" / "scenarios" / "pair.toml"  # 4 robots, 50 Hz
ROBOTS = ("r1", "r2", "r3", "r4")
V_MAX, W_MAX = 0.26, 1.82  # pair.toml's [control]
GUARD_TIMEOUT = 0.25  # s, robot-guard's default --timeout
RATE = 50.0  # Hz, the chain's frame rate
SIM_CMD_TIMEOUT = 0.5  # s of sim time, fleet-sim's default --cmd-timeout
DROP_AFTER = 2.0  # s of frame time, the bridge's default --drop-after
REACT = 5.0  # s, bound on waiting for a reaction the benches time in ms: only a hang fails it
SLACK = 1.0  # s a timeout's zero may come late on a loaded machine (a 4x longer timeout fails)
WINDOW = 25  # base outputs after a zero that must all be zeros (0.5-1 s of the guard's output)
START = 90.0  # s, bound on the chain's start-up (12 Python processes on 2 cores)
SETTLE = 30.0  # s, bound on the chain coming back after a fault
ENC = zenoh.Encoding(ENCODING)
MOVES = 0.01  # m a driving robot covers in the sim before it counts as moving (0.26 m/s max)
STILL = 0.5  # s of sim time without a change of pose: standing still (25 frames)
Slots = dict[str, tuple[float, float]]  # robot -> its slot (desired x, y), m


def long_scenario(tmp: Path, duration: float = 3600.0) -> Path:
    """pair.toml with a duration that outlasts the module (the sim ends at the duration)."""
    text = re.sub(r"(?m)^duration = .*$", f"duration = {duration}", PAIR.read_text())
    path = tmp / "pair-long.toml"
    path.write_text(text)
    return path


def is_zero(c: Command) -> bool:
    return c.v == 0.0 and c.w == 0.0


class Chain:
    """The live chain and what the test's session sees of it."""

    def __init__(self, scenario: Path, tmp: Path) -> None:
        self.scenario, self.tmp = scenario, tmp
        self.fleet = unique_fleet("proc")
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.procs = Processes()
        self.common = child_args(self.endpoint, self.fleet)
        self.router = self.start_router()
        try:
            self.bus = open_when_up(self.peer_config(), timeout=30.0)
        except BaseException:
            self.procs.close()
            raise
        self.bases = Recorder(self.bus, keys.all_bases(self.fleet))
        self.cmds = Recorder(self.bus, keys.all_cmds(self.fleet))
        self.frames = Recorder(self.bus, keys.frame(self.fleet))
        self.truth = Recorder(self.bus, keys.truth(self.fleet))
        self.telemetry = Recorder(self.bus, keys.all_telemetry(self.fleet))
        self.states = Recorder(self.bus, keys.all_guards(self.fleet))
        try:
            self.bridge = self.start_bridge()
            self.guards = {r: self.start_guard(r) for r in ROBOTS}
            self.agents = {r: self.start_agent(r) for r in ROBOTS}
            wait_until(
                lambda: self.tokens("alive") == self.tokens("guard") == set(ROBOTS),
                START,
                "every agent's and guard's token",
            )
            self.arm()
            self.sim = self.start_sim()
            self.wait_healthy(START)
        except BaseException:
            print(self.close())  # every process ended, by pid, and what each said
            raise

    def peer_config(self) -> zenoh.Config:
        return zenoh_config(
            mode="peer",
            connect=[self.endpoint],
            listen=["tcp/127.0.0.1:0"],
            multicast_scouting=False,
        )

    # -- processes -------------------------------------------------------------------------

    def start(self, *args: str) -> Process:
        return self.procs.start(*args)

    def start_router(self) -> Process:
        return self.start(
            "-m", "fleet", "router", "--listen", self.endpoint, "--no-multicast-scouting"
        )

    def start_bridge(self) -> Process:
        return self.start(
            "-m", "mocap_bridge", "--source", "sim", "--team", str(self.scenario), *self.common
        )

    def start_guard(self, robot: str) -> Process:
        return self.start("-m", "robot_guard", str(self.scenario), "--robot", robot, *self.common)

    def start_agent(self, robot: str) -> Process:
        return self.start("-m", "robot_agent", str(self.scenario), "--robot", robot, *self.common)

    def start_sim(self) -> Process:
        return self.start("-m", "sim", str(self.scenario), "--start-when-alive", *self.common)

    def start_recorder(self, name: str) -> Process:
        out, stats = self.tmp / f"{name}.rrd", self.tmp / f"{name}.json"
        return self.start(
            "-m", "fleet", "record", "--team", str(self.scenario), "--out", str(out),
            "--stats", str(stats), *self.common,
        )  # fmt: skip

    def arm(self, robots: tuple[str, ...] = ()) -> None:
        outcome = send(self.bus, self.fleet, make_estop(False, robots, why="test"), timeout=20.0)
        assert outcome.targets, "\n".join(outcome.lines())
        assert not outcome.unconfirmed(), "\n".join(outcome.lines())

    def close(self) -> str:
        for r in (self.bases, self.cmds, self.frames, self.truth, self.telemetry, self.states):
            r.__exit__(None, None, None)
        self.bus.close()  # type: ignore[no-untyped-call]  # untyped in zenoh's stubs
        return self.procs.close()

    # -- what the test sees ----------------------------------------------------------------

    def tokens(self, kind: str) -> set[str]:
        key = keys.all_alive(self.fleet) if kind == "alive" else keys.all_guards(self.fleet)
        found = set()
        for reply in self.bus.liveliness().get(key, timeout=1.0):
            if reply.ok is not None:
                robot = keys.robot_of(str(reply.ok.key_expr))
                if robot is not None:
                    found.add(robot)
        return found

    def recording(self) -> bool:
        """Whether a recorder holds its token."""
        replies = self.bus.liveliness().get(keys.recorder_alive(self.fleet), timeout=1.0)
        return any(reply.ok is not None for reply in replies)

    def guard_state(self, robot: str) -> GuardState | None:
        for reply in self.bus.get(keys.guard(self.fleet, robot), timeout=1.0):
            if reply.ok is not None:
                return msgspec.msgpack.decode(reply.ok.payload.to_bytes(), type=GuardState)
        return None

    def base(self, robot: str, since: float = 0.0) -> list[tuple[float, Command]]:
        """(arrival wall time, command) of each base command of ``robot`` from ``since`` on."""
        key = keys.base(self.fleet, robot)
        decoder = msgspec.msgpack.Decoder(Command)
        return [
            (s.at, decoder.decode(s.payload))
            for s in self.bases.samples()
            if s.key == key and s.at >= since
        ]

    def agent_cmds(self, robot: str) -> list[tuple[float, Command]]:
        key = keys.cmd(self.fleet, robot)
        decoder = msgspec.msgpack.Decoder(Command)
        return [(s.at, decoder.decode(s.payload)) for s in self.cmds.samples() if s.key == key]

    def statuses(self, robot: str, since: float) -> list[str]:
        key = keys.telemetry(self.fleet, robot)
        decoder = msgspec.msgpack.Decoder(Telemetry)
        return [
            decoder.decode(s.payload).status
            for s in self.telemetry.samples()
            if s.key == key and s.at >= since
        ]

    def first_zero_after(self, robot: str, at: float) -> float | None:
        return min((t for t, c in self.base(robot) if t >= at and is_zero(c)), default=None)

    def zero_after(self, robot: str, at: float, what: str, timeout: float = REACT) -> float:
        """Seconds from ``at`` to the first zero at ``robot``'s base after it."""
        wait_until(lambda: self.first_zero_after(robot, at) is not None, timeout, what)
        zero = self.first_zero_after(robot, at)
        assert zero is not None
        return zero - at

    def first_zero_reason(self, robot: str, at: float) -> str:
        """Why ``robot``'s guard first zeroed after ``at``: the reason of the first GuardState
        it published after it with a zero reason (a guard publishes on every change)."""
        key = keys.guard(self.fleet, robot)
        decoder = msgspec.msgpack.Decoder(GuardState)

        def reason() -> str | None:
            published = (
                decoder.decode(s.payload)
                for s in self.states.samples()
                if s.key == key and s.at >= at
            )
            return next((str(st.zero) for st in published if st.zero), None)

        wait_until(lambda: reason() is not None, REACT, f"{robot}'s GuardState with a zero")
        found = reason()
        assert found is not None
        return found

    def zeros_after(self, robot: str, at: float, count: int = WINDOW) -> list[Command]:
        """The first ``count`` base outputs of ``robot`` from ``at`` on, waiting for them."""
        wait_until(
            lambda: len(self.base(robot, at)) >= count, SETTLE, f"{count} outputs at {robot}'s base"
        )
        return [c for _, c in self.base(robot, at)[:count]]

    def poses(self, robot: str, since: float) -> list[tuple[float, tuple[float, float, float]]]:
        """(sim time, pose) of ``robot`` in each ``sim/truth`` frame that arrived from ``since``."""
        decoder = msgspec.msgpack.Decoder(Frame)
        frames = [decoder.decode(s.payload) for s in self.truth.samples() if s.at >= since]
        return [(f.stamp, pose_of(f, robot)) for f in frames]

    def still_since(self, robot: str, since: float) -> float | None:
        """Sim time from ``robot``'s last move in the truth frames since ``since`` to the newest
        frame (how long it has stood still); None before two frames."""
        poses = self.poses(robot, since)
        if len(poses) < 2:
            return None
        moves = [b[0] for a, b in itertools.pairwise(poses) if a[1] != b[1]]
        return poses[-1][0] - (moves[-1] if moves else poses[0][0])

    def moved(self, robot: str, since: float) -> float:
        """How far ``robot`` went (m, straight line) in the truth frames from ``since``."""
        poses = self.poses(robot, since)
        return math.dist(poses[0][1][:2], poses[-1][1][:2]) if len(poses) >= 2 else 0.0

    def drives(self, robot: str, since: float) -> bool:
        return any(t >= since and not is_zero(c) for t, c in self.base(robot))

    def last_frame(self) -> Frame | None:
        samples = self.frames.samples()
        if not samples:
            return None
        return msgspec.msgpack.decode(samples[-1].payload, type=Frame)

    def active(self) -> list[str]:
        frame = self.last_frame()
        return [] if frame is None or frame.active is None else list(frame.active)

    def frames_since(self, at: float) -> int:
        return sum(1 for s in self.frames.samples() if s.at >= at)

    def wait_healthy(self, timeout: float = SETTLE) -> None:
        """Every robot active and every base driving (a non-zero command) from now on."""
        since = time.time()
        wait_until(
            lambda: self.active() == list(ROBOTS) and all(self.drives(r, since) for r in ROBOTS),
            timeout,
            "every robot active and driving",
        )


@pytest.fixture(scope="module")
def chain(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Chain]:
    tmp = tmp_path_factory.mktemp("proc")
    built = Chain(long_scenario(tmp), tmp)
    yield built
    built.close()


@pytest.fixture
def healthy(chain: Chain, request: pytest.FixtureRequest) -> Iterator[Chain]:
    """The chain, healthy before the test and again after it (else the test fails)."""
    chain.wait_healthy()
    yield chain
    report = getattr(request.node, "rep_call", None)
    if report is not None and report.failed:
        for p in chain.procs:
            print(f"--- {' '.join(p.args)}\n{p.output()}")
        return
    chain.wait_healthy()


def test_an_estop_for_one_driving_robot_stops_it_in_the_sim_and_the_others_drive_on(
    healthy: Chain,
) -> None:
    """``fleet stop --robot r2`` (its publisher, :func:`lab.live.estop.send`) while the
    fleet drives in the real sim: r2's ground truth (``sim/truth``) stands still, the others'
    keeps moving, and a ``fleet go`` for it sets it moving again. First in the module, while
    the targets still walk (60 s of sim time), so every robot has somewhere to go."""
    chain, robot = healthy, "r2"
    others = [r for r in ROBOTS if r != robot]
    began = time.time()
    wait_until(  # the positive control: every robot, r2 included, moves in the sim
        lambda: all(chain.moved(r, began) > MOVES for r in ROBOTS), SETTLE, "every robot moving"
    )
    sent = time.time()
    outcome = send(chain.bus, chain.fleet, make_estop(True, (robot,), why="test"), timeout=20.0)
    wait_until(
        lambda: (chain.still_since(robot, sent) or 0.0) >= STILL,
        SETTLE,
        f"{robot} standing still in the sim for {STILL} s of sim time after its e-stop",
    )
    stood = time.time()
    poses = chain.poses(robot, sent)
    moves = [b[0] for a, b in itertools.pairwise(poses) if a[1] != b[1]]
    coasted = (moves[-1] if moves else poses[0][0]) - poses[0][0]
    wait_until(  # the others drive on, after r2 stood still
        lambda: all(chain.moved(r, stood) > MOVES for r in others), SETTLE, "the others moving"
    )
    assert chain.moved(robot, stood) == 0.0, f"{robot} moved again while stopped"
    assert outcome.confirmed() == [robot], "\n".join(outcome.lines())
    state = chain.guard_state(robot)
    assert state is not None
    assert (state.armed, state.zero) == (False, "estopped")
    assert all(is_zero(c) for c in chain.zeros_after(robot, stood))  # zeros from its guard
    went = time.time()
    chain.arm((robot,))
    wait_until(lambda: chain.moved(robot, went) > MOVES, SETTLE, f"{robot} moving after its go")
    print(
        f"FIGURE e-stop of {robot} while driving: it moved {coasted:.2f} s of sim time after "
        f"the stop was put, then stood still; the other {len(others)} drove on"
    )


def test_an_agent_killed_zeroes_its_base_at_once_leaves_active_and_rejoins_on_restart(
    healthy: Chain,
) -> None:
    chain, robot = healthy, "r2"
    others = [r for r in ROBOTS if r != robot]
    killed = time.time()
    chain.agents[robot].kill()  # SIGKILL
    took = chain.zero_after(robot, killed, "the guard's zero after the agent's kill -9")
    wait_until(lambda: robot not in chain.active(), 10.0, f"{robot} to leave the active set")
    left = time.time() - killed
    state = chain.guard_state(robot)
    assert state is not None
    assert state.zero == "no_agent"
    assert chain.first_zero_reason(robot, killed) == "no_agent"  # at once, not by the timeout
    after = chain.zeros_after(robot, killed + took)  # the window: its next outputs
    assert all(is_zero(c) for c in after)
    since = time.time()
    wait_until(lambda: all(chain.drives(r, since) for r in others), 10.0, "the others driving")
    assert chain.active() == others
    restarted = time.time()
    chain.agents[robot] = chain.start_agent(robot)
    wait_until(lambda: robot in chain.active(), START, f"{robot} back in the active set")
    back = time.time() - restarted
    wait_until(lambda: chain.drives(robot, restarted), 10.0, f"{robot}'s base driving again")
    drove = time.time() - restarted
    print(
        f"FIGURE agent kill -9: zero at the base {took * 1e3:.1f} ms after SIGKILL, out of the "
        f"active set after {left * 1e3:.0f} ms; restarted: active after {back:.1f} s, "
        f"driving after {drove:.1f} s (process start-up included)"
    )


def test_an_agent_stopped_times_out_to_zero_and_resumes_without_a_jump(healthy: Chain) -> None:
    """Stopped for 0.6 s: under STAMP_JUMP, so only the stale window (which no stale tick of
    the stopped agent saw) tells the agent that frames were lost and its PID must start over."""
    chain, robot = healthy, "r3"
    agent = chain.agents[robot]
    stopped = time.time()
    agent.signal(signal.SIGSTOP)
    try:
        last_cmd = max((t for t, _ in chain.agent_cmds(robot)), default=stopped)
        took = chain.zero_after(
            robot, stopped, "the guard's timeout zero", timeout=GUARD_TIMEOUT + SLACK
        )
        state = chain.guard_state(robot)
        assert state is not None
        assert state.zero == "timeout"
        assert chain.first_zero_reason(robot, stopped) == "timeout"
        # The fault's length (under STAMP_JUMP), not a wait for something: a stop of 0.6 s.
        time.sleep(max(0.0, stopped + 0.6 - time.time()))
        after = [c for t, c in chain.base(robot) if t >= stopped + took]
        assert after
        assert all(is_zero(c) for c in after)
    finally:
        resumed = time.time()
        agent.signal(signal.SIGCONT)
    wait_until(lambda: chain.drives(robot, resumed), 10.0, f"{robot} driving after SIGCONT")
    first = next(c for t, c in chain.base(robot) if t >= resumed and not is_zero(c))
    wait_until(
        lambda: any(t >= resumed and c.frame_seq >= 0 for t, c in chain.agent_cmds(robot)),
        10.0,
        f"{robot}'s agent commanding after SIGCONT",
    )
    own = next(c for t, c in chain.agent_cmds(robot) if t >= resumed and c.frame_seq >= 0)
    key = keys.telemetry(chain.fleet, robot)
    decoder = msgspec.msgpack.Decoder(Telemetry)
    wait_until(
        lambda: any(s.key == key and s.at >= resumed for s in chain.telemetry.samples()),
        10.0,
        "its telemetry",
    )
    report = next(
        tel
        for s in chain.telemetry.samples()
        if s.key == key and (tel := decoder.decode(s.payload)).seq == own.seq
    )
    since_last = stopped + took - last_cmd
    print(
        f"FIGURE agent SIGSTOP: zero at the base {took * 1e3:.1f} ms after SIGSTOP "
        f"({since_last * 1e3:.1f} ms after its last command; timeout 250 ms); after SIGCONT "
        f"(0.6 s later) its first command from a frame (v, w) = ({own.v:.4f}, {own.w:.4f}), status "
        f"{report.status}, pid_i = {report.pid_i}, pid_d = {report.pid_d}; first at the base "
        f"({first.v:.4f}, {first.w:.4f})"
    )
    assert since_last >= GUARD_TIMEOUT - 0.05  # not sooner (load can only make it later)
    assert abs(first.v) <= V_MAX
    assert abs(first.w) <= W_MAX
    assert report.status == "ok"
    # The frames sent while it was stopped may wait in its socket and be answered in order on
    # the resume: the first answered is then the frame right after its last one, no frame was
    # lost and the PID goes on (no jump: within the limits, above). When the first answered
    # frame is beyond the stale window from its last one, the PID must start over.
    before = [c for t, c in chain.agent_cmds(robot) if t < stopped and c.frame_seq >= 0]
    gap = own.stamp - before[-1].stamp if before else math.inf
    if gap > STALE_PERIODS / RATE + 1e-9:
        assert report.pid_i == report.pid_d == (0.0, 0.0), f"frame-time gap {gap:.3f} s"


def pose_of(frame: Frame, robot: str) -> tuple[float, float, float]:
    body = next(b for b in frame.bodies if b.id == robot)
    return (body.x, body.y, body.yaw)


def test_a_guard_killed_the_sim_stops_the_robot_and_a_restarted_guard_waits_for_a_go(
    healthy: Chain,
) -> None:
    chain, robot = healthy, "r1"
    killed = time.time()
    chain.guards[robot].kill()
    wait_until(lambda: robot not in chain.active(), 10.0, f"{robot} to leave the active set")
    left = time.time() - killed
    wait_until(  # the sim's timeout (0.5 s of sim time), then still for 0.8 s of sim time
        lambda: (chain.still_since(robot, killed) or 0.0) >= 0.8, SETTLE, f"{robot} still"
    )

    decoder = msgspec.msgpack.Decoder(Frame)
    truth = [(s.at, decoder.decode(s.payload)) for s in chain.truth.samples() if s.at >= killed]
    at_kill = truth[0][1]
    moved = [
        f for (_, f), (_, g) in itertools.pairwise(truth) if pose_of(f, robot) != pose_of(g, robot)
    ]
    last_move = moved[-1].stamp if moved else at_kill.stamp
    still = last_move - at_kill.stamp
    assert truth[-1][1].stamp - last_move >= 0.8, "the robot still moved"
    restarted = time.time()
    chain.guards[robot] = chain.start_guard(robot)
    wait_until(lambda: chain.guard_state(robot) is not None, START, "the restarted guard")
    state = chain.guard_state(robot)
    assert state is not None
    assert (state.armed, state.zero) == (False, "disarmed")
    # The window: the new guard's first outputs (1 s of its heartbeat), all zeros; the same
    # stream shows the drive after the go below.
    first = chain.zeros_after(robot, restarted)
    assert all(is_zero(c) for c in first), "a restarted guard drove before a go"
    assert robot not in chain.active()
    went = time.time()
    chain.arm((robot,))
    wait_until(lambda: chain.drives(robot, went), 10.0, f"{robot} driving after its go")
    wait_until(lambda: robot in chain.active(), 10.0, f"{robot} back in the active set")
    print(
        f"FIGURE guard kill -9: out of the active set after {left * 1e3:.0f} ms; the sim moved "
        f"the robot for {still:.2f} s of sim time after the kill (its --cmd-timeout is "
        f"{SIM_CMD_TIMEOUT} s), then held it; the restarted guard sent only zeros until the go"
    )
    assert still <= SIM_CMD_TIMEOUT + 0.2


def test_the_bridge_killed_the_agents_go_stale_and_send_zeros_and_resume_on_restart(
    healthy: Chain,
) -> None:
    chain = healthy
    killed = time.time()
    chain.bridge.kill()
    zeros = {r: chain.zero_after(r, killed, f"{r}'s zero without frames") for r in ROBOTS}
    for r in ROBOTS:
        after = chain.zeros_after(r, killed + zeros[r], 20)  # the agents' stale zeros
        assert all(is_zero(c) for c in after), r
    wait_until(
        lambda: all("stale" in chain.statuses(r, killed) for r in ROBOTS), SETTLE, "all stale"
    )
    restarted = time.time()
    chain.bridge = chain.start_bridge()
    chain.wait_healthy(START)
    back = time.time() - restarted
    frame = chain.last_frame()
    assert frame is not None
    print(
        f"FIGURE bridge kill -9: every base zero {max(zeros.values()) * 1e3:.0f} ms after the "
        f"kill at worst (agents stale), zeros at 50 Hz meanwhile; restarted: every robot "
        f"active and driving {back:.1f} s later (process start-up included)"
    )


def test_the_sim_killed_the_agents_go_stale_and_take_the_restarted_one(healthy: Chain) -> None:
    chain = healthy
    killed = time.time()
    chain.sim.kill()
    zeros = {r: chain.zero_after(r, killed, f"{r}'s zero without frames") for r in ROBOTS}
    wait_until(
        lambda: all("stale" in chain.statuses(r, killed) for r in ROBOTS), SETTLE, "all stale"
    )
    restarted = time.time()
    chain.sim = chain.start_sim()
    chain.wait_healthy(START)
    back = time.time() - restarted
    decoder = msgspec.msgpack.Decoder(Frame)
    seqs = [decoder.decode(s.payload).seq for s in chain.frames.samples() if s.at >= restarted]
    print(
        f"FIGURE sim kill -9: every base zero {max(zeros.values()) * 1e3:.0f} ms after the kill "
        f"at worst; restarted: frames from seq {seqs[0]}, every robot active and driving "
        f"{back:.1f} s later"
    )
    assert seqs[0] <= 5  # the restarted sim counts from 0 again, and the agents took it


def test_the_recorder_killed_and_restarted_the_fleet_goes_on_and_it_records(
    healthy: Chain,
) -> None:
    chain = healthy
    first = chain.start_recorder("first")
    wait_until(lambda: chain.recording(), START, "the first recorder's token")
    killed = time.time()
    first.kill()
    # The fleet goes on: a second's worth of commands (4 robots at 50 Hz) and every base driving.
    wait_until(
        lambda: (
            sum(1 for s in chain.cmds.samples() if s.at >= killed) >= 4 * 50
            and all(chain.drives(r, killed) for r in ROBOTS)
        ),
        SETTLE,
        "200 agent commands and every base driving after the recorder's kill",
    )
    cmds = sum(1 for s in chain.cmds.samples() if s.at >= killed)
    second = chain.start_recorder("second")
    wait_until(lambda: not chain.recording(), 10.0, "the first recorder's token to go")
    wait_until(lambda: chain.recording(), START, "the second recorder's token")
    started = time.time()
    wait_until(lambda: chain.frames_since(started) >= 100, 10.0, "100 frames (2 s)")
    assert second.stop() == 0
    stats = msgspec.json.decode((chain.tmp / "second.json").read_bytes())
    print(
        f"FIGURE recorder kill -9: {cmds} agent commands after it, every base driving; the "
        f"restarted recorder recorded {stats['frames']} frames, {stats['gaps']} missing"
    )
    assert stats["frames"] >= 80  # 2 s at 50 Hz, less what came before it subscribed
    assert stats["gaps"] == 0


def test_the_router_killed_the_guards_deadman_stops_every_robot_until_a_go(
    healthy: Chain,
) -> None:
    """The children are peers that also listen on loopback (``child_args``): once the router
    has told them of each other, frames and commands go peer to peer, so a dead router stops
    none of them. But the router holds the e-stop latch (lab.live.latch), and a guard that
    hears no latch for its ``--link-timeout`` (0.5 s) cannot know whether a stop was sent:
    it zeroes its base and disarms (the deadman; "losing the stop signal is itself a stop").
    The restarted router's latch is empty, so the guards hear it again but stay disarmed until
    a ``fleet go``; then every robot drives again. The peers link to the restarted router by
    themselves (zenoh retries its ``connect`` endpoints: 1 s, then doubling up to 4 s)."""
    chain = healthy
    killed = time.time()
    chain.router.kill()
    reasons = {r: chain.first_zero_reason(r, killed) for r in ROBOTS}  # the deadman's: "link"
    zero_at = {r: killed + chain.zero_after(r, killed, f"{r}'s deadman zero") for r in ROBOTS}
    # The frames go on without the router (peer to peer): a second's worth after the deadman.
    fired = max(zero_at.values())
    wait_until(lambda: chain.frames_since(fired) >= RATE, SETTLE, "a second of frames")
    frames_during = chain.frames_since(killed)
    window = time.time() - killed
    # The window: each base's outputs after its deadman zero, all zeros.
    after = {r: chain.zeros_after(r, t) for r, t in zero_at.items()}
    driving_after = {r: not all(is_zero(c) for c in cs) for r, cs in after.items()}
    states = {r: chain.guard_state(r) for r in ROBOTS}
    restarted = time.time()
    chain.router = chain.start_router()
    config = zenoh_config(mode="client", connect=[chain.endpoint], multicast_scouting=False)
    with (
        open_when_up(config, timeout=30.0) as client,
        Recorder(client, keys.frame(chain.fleet)) as seen,
    ):
        opened = time.time() - restarted
        wait_until(lambda: len(seen) > 0, 30.0, "frames through the restarted router")
        through = time.time() - restarted
        robots: set[str] = set()

        def every_token() -> bool:  # the peers relink one by one (their retry back-off)
            for reply in client.liveliness().get(keys.all_alive(chain.fleet), timeout=1.0):
                if reply.ok is not None and (r := keys.robot_of(str(reply.ok.key_expr))):
                    robots.add(r)
            return robots == set(ROBOTS)

        wait_until(every_token, 30.0, "every agent's token through the restarted router")

        def linked_disarmed() -> bool:
            now = [chain.guard_state(r) for r in ROBOTS]
            return all(s is not None and s.link and not s.armed for s in now)

        wait_until(linked_disarmed, 30.0, "every guard hearing the new latch, still disarmed")
        back = time.time()
        assert not any(chain.drives(r, back) for r in ROBOTS)
    chain.arm()  # fleet go: through the new router, latched there
    print(
        f"FIGURE router kill -9: {frames_during} frames in {window:.1f} s while it was gone "
        f"({frames_during / window:.0f} Hz); bases zeroed "
        f"{max(zero_at.values()) - killed:.2f} s after it at the "
        f"latest; restarted: a new client connected after {opened:.1f} s and got frames "
        f"through it {through:.1f} s after the restart, tokens {sorted(robots)}"
    )
    assert reasons == dict.fromkeys(ROBOTS, "link"), reasons
    assert not any(driving_after.values()), driving_after
    assert all(s is not None and (s.armed, s.link) == (False, False) for s in states.values())
    assert all(s is not None and s.zero == "link" for s in states.values()), states
    assert robots == set(ROBOTS)


# -- a robot occluded for 5 s: a chain fed by the test ----------------------------------------


class Feed:
    """Publishes ``sim/truth`` frames at 50 Hz from a thread: the scenario's start poses, with
    the bodies in ``hidden`` sent ``valid = false``."""

    def __init__(self, bus: zenoh.Session, fleet: str, bodies: list[Body]) -> None:
        self.pub = bus.declare_publisher(keys.truth(fleet), encoding=ENC)
        self.bodies = bodies
        self.hidden: set[str] = set()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def run(self) -> None:
        seq, start = 0, time.monotonic()
        while not self.stop.is_set():
            hidden = set(self.hidden)
            bodies = [
                Body(id=b.id, kind=b.kind, x=math.nan, y=math.nan, yaw=math.nan, valid=False)
                if b.id in hidden
                else b
                for b in self.bodies
            ]
            frame = Frame(seq=seq, stamp=seq * 0.02, bodies=bodies, sent=time.time())
            self.pub.put(encode(frame))
            seq += 1
            self.stop.wait(max(0.0, start + seq * 0.02 - time.monotonic()))

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5.0)
        self.pub.undeclare()  # type: ignore[no-untyped-call]  # untyped in zenoh's stubs


def start_bodies() -> list[Body]:
    from fleet.config.loader import load_scenario

    scenario = load_scenario(str(PAIR))
    robots = [Body(id=r.id, kind="robot", x=r.pose[0], y=r.pose[1], yaw=r.pose[2])
              for r in scenario.robots]  # fmt: skip
    targets = [
        Body(id=t.id, kind="target", x=t.path[0][1], y=t.path[0][2]) for t in scenario.targets
    ]
    return robots + targets


def test_a_robot_occluded_for_5_s_leaves_the_active_set_and_comes_back(
    procs: Processes, tmp_path: Path
) -> None:
    """Timed in frame time, by the stamps of the bridge's own frames (the feed's), not by the
    wall clock: ``--drop-after`` counts frame time."""
    fleet = unique_fleet("occl")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    procs.start("-m", "fleet", "router", "--listen", endpoint, "--no-multicast-scouting")
    config = zenoh_config(
        mode="peer", connect=[endpoint], listen=["tcp/127.0.0.1:0"], multicast_scouting=False
    )
    common = child_args(endpoint, fleet)
    robot = "r3"
    others = [r for r in ROBOTS if r != robot]
    with (
        open_when_up(config, timeout=30.0) as bus,
        Recorder(bus, keys.frame(fleet)) as frames,
        Recorder(bus, keys.all_telemetry(fleet)) as telemetry,
    ):
        procs.start("-m", "mocap_bridge", "--source", "sim", "--team", str(PAIR),
                    "--no-guards", *common)  # fmt: skip
        for r in ROBOTS:
            procs.start("-m", "robot_agent", str(PAIR), "--robot", r, *common)
        feed = Feed(bus, fleet, start_bodies())
        fdec = msgspec.msgpack.Decoder(Frame)
        tdec = msgspec.msgpack.Decoder(Telemetry)

        def seen() -> list[Frame]:
            return [fdec.decode(s.payload) for s in frames.samples()]

        def active() -> list[str] | None:
            samples = frames.samples()
            return fdec.decode(samples[-1].payload).active if samples else None

        def slots(since: float) -> Slots | None:
            """Each other robot's newest slot (``desired``, status ok) since ``since``, once
            every one of them has one."""
            found: Slots = {}
            for s in telemetry.samples():
                tel = tdec.decode(s.payload)
                robot_of = keys.robot_of(s.key)
                if s.at >= since and tel.status == "ok" and robot_of in others:
                    found[str(robot_of)] = tel.desired
            return found if len(found) == len(others) else None

        def slots_when(since: float, test: Callable[[Slots], bool], what: str) -> Slots:
            """The others' slots since ``since`` once ``test`` holds for them."""
            wait_until(lambda: (now := slots(since)) is not None and test(now), 10.0, what)
            now = slots(since)
            assert now is not None
            return now

        def shift(a: Slots, b: Slots) -> float:
            return max(math.dist(a[r], b[r]) for r in others)

        try:
            wait_until(lambda: active() == list(ROBOTS), START, "every robot active")
            before = slots_when(time.time(), lambda _: True, "the others' slots")
            feed.hidden = {robot}
            wait_until(lambda: robot not in (active() or []), 10.0, f"{robot} out of the set")
            out = active()
            during = slots_when(
                time.time(), lambda d: shift(before, d) > 0.05, "the others' slots for 3"
            )
            hid = next(f.stamp for f in seen() if robot in {b.id for b in f.bodies if not b.valid})
            wait_until(lambda: seen()[-1].stamp - hid >= 5.0, 20.0, "5 s (frame time) hidden")
            feed.hidden = set()
            wait_until(lambda: robot in (active() or []), 10.0, f"{robot} back in the set")
            after = slots_when(
                time.time(), lambda d: shift(before, d) < 0.01, "the others' slots for 4"
            )
        finally:
            feed.close()
    stream = seen()
    # After its first occluded frame: before it, the robot may not have joined the set yet.
    gone = next(
        f.stamp for f in stream if f.stamp >= hid and f.active is not None and robot not in f.active
    )
    shown = next(
        f.stamp for f in stream if f.stamp > gone and robot in {b.id for b in f.bodies if b.valid}
    )
    came = next(f.stamp for f in stream if f.stamp >= shown and robot in (f.active or []))
    left, back = gone - hid, came - shown
    moved, returned = shift(before, during), shift(before, after)
    print(
        f"FIGURE occluded 5 s: {robot} left the active set {left:.2f} s (frame time) after its "
        f"first occluded frame (--drop-after {DROP_AFTER} s), active {out}; the others' slots "
        f"moved up to {moved:.3f} m (formation of 3); back in the set {back * 1e3:.0f} ms "
        f"(frame time) after it was seen again, the slots back within {returned:.4f} m"
    )
    assert out == others
    assert DROP_AFTER - 0.05 <= left <= DROP_AFTER + 0.1  # frame time: no load in it
    assert moved > 0.05  # the others re-formed without it
    assert back <= 0.1  # frame time: within 5 frames of being seen again
    assert returned < 0.01

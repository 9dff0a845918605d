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
single samples on a shared machine; the bounds are generous (targets in
docs/reliability.md; exact figures come from ``fleet bench faults``).
"""

from __future__ import annotations

import itertools
import math
import re
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import msgspec
import pytest
import zenoh

from fleet.live.estop import make_estop, send
from fleet.wire import keys
from fleet.wire.messages import ENCODING, Body, Command, Frame, GuardState, Telemetry, encode
from fleet.wire.zsession import child_args, zenoh_config
from robot_agent.controller import STALE_PERIODS
from robot_guard.guard import DEFAULT_LINK_TIMEOUT
from tests.conftest import Recorder, wait_until
from tests.live.procs import ROOT, Process, Processes, free_port, open_when_up, unique_fleet

PAIR = ROOT / "deploy" / "scenarios" / "pair.toml"  # 4 robots, 50 Hz
ROBOTS = ("r1", "r2", "r3", "r4")
V_MAX, W_MAX = 0.26, 1.82  # pair.toml's [control]
GUARD_TIMEOUT = 0.25  # s, robot-guard's default --timeout
RATE = 50.0  # Hz, the chain's frame rate
SIM_CMD_TIMEOUT = 0.5  # s of sim time, fleet-sim's default --cmd-timeout
DROP_AFTER = 2.0  # s of frame time, the bridge's default --drop-after
BOUND_S = 0.15  # s: room for a loaded test machine above each target
START = 90.0  # s, bound on the chain's start-up (12 Python processes on 2 cores)
SETTLE = 30.0  # s, bound on the chain coming back after a fault
ENC = zenoh.Encoding(ENCODING)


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
        for r in (self.bases, self.cmds, self.frames, self.truth, self.telemetry):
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

    def zero_after(self, robot: str, at: float, what: str) -> float:
        """Seconds from ``at`` to the first zero at ``robot``'s base after it."""
        wait_until(lambda: self.first_zero_after(robot, at) is not None, 10.0, what)
        zero = self.first_zero_after(robot, at)
        assert zero is not None
        return zero - at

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
    time.sleep(0.5)  # a window in which the base must get nothing but zeros
    after = [c for t, c in chain.base(robot) if t >= killed + took]
    assert after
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
    assert took <= BOUND_S


def test_an_agent_stopped_times_out_to_zero_and_resumes_without_a_jump(healthy: Chain) -> None:
    """Stopped for 0.6 s: under STAMP_JUMP, so only the stale window (which no stale tick of
    the stopped agent saw) tells the agent that frames were lost and its PID must start over."""
    chain, robot = healthy, "r3"
    agent = chain.agents[robot]
    stopped = time.time()
    agent.signal(signal.SIGSTOP)
    try:
        last_cmd = max((t for t, _ in chain.agent_cmds(robot)), default=stopped)
        took = chain.zero_after(robot, stopped, "the guard's timeout zero")
        state = chain.guard_state(robot)
        assert state is not None
        assert state.zero == "timeout"
        time.sleep(max(0.0, stopped + 0.6 - time.time()))
        after = [c for t, c in chain.base(robot) if t >= stopped + took]
        assert after
        assert all(is_zero(c) for c in after)
    finally:
        resumed = time.time()
        agent.signal(signal.SIGCONT)
    wait_until(lambda: chain.drives(robot, resumed), 10.0, f"{robot} driving after SIGCONT")
    first = next(c for t, c in chain.base(robot) if t >= resumed and not is_zero(c))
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
    assert took <= GUARD_TIMEOUT + BOUND_S
    assert since_last >= GUARD_TIMEOUT - 0.05  # it was the timeout, not something sooner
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
    time.sleep(1.5)  # the sim's timeout (0.5 s of sim time), then still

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
    wait_until(lambda: len(chain.base(robot, restarted)) > 0, 10.0, "the new guard's zeros")
    time.sleep(1.0)
    assert not chain.drives(robot, restarted), "a restarted guard drove before a go"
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
    time.sleep(1.0)
    for r in ROBOTS:
        after = [c for t, c in chain.base(r) if t >= killed + zeros[r]]
        assert len(after) >= 20, r
        assert all(is_zero(c) for c in after), r
        assert "stale" in chain.statuses(r, killed), r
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
    assert max(zeros.values()) <= 0.06 + BOUND_S


def test_the_sim_killed_the_agents_go_stale_and_take_the_restarted_one(healthy: Chain) -> None:
    chain = healthy
    killed = time.time()
    chain.sim.kill()
    zeros = {r: chain.zero_after(r, killed, f"{r}'s zero without frames") for r in ROBOTS}
    time.sleep(1.0)
    assert all("stale" in chain.statuses(r, killed) for r in ROBOTS)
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
    assert max(zeros.values()) <= 0.06 + BOUND_S


def test_the_recorder_killed_and_restarted_the_fleet_goes_on_and_it_records(
    healthy: Chain,
) -> None:
    chain = healthy
    first = chain.start_recorder("first")
    wait_until(lambda: chain.recording(), START, "the first recorder's token")
    killed = time.time()
    first.kill()
    time.sleep(1.0)
    cmds = sum(1 for s in chain.cmds.samples() if s.at >= killed)
    for r in ROBOTS:
        assert chain.drives(r, killed), r
    second = chain.start_recorder("second")
    wait_until(lambda: not chain.recording(), 10.0, "the first recorder's token to go")
    wait_until(lambda: chain.recording(), START, "the second recorder's token")
    started = time.time()
    wait_until(lambda: chain.frames_since(started) >= 100, 10.0, "100 frames (2 s)")
    assert second.stop() == 0
    stats = msgspec.json.decode((chain.tmp / "second.json").read_bytes())
    print(
        f"FIGURE recorder kill -9: {cmds} agent commands in the 1 s after it (4 robots at "
        f"50 Hz); the restarted recorder recorded {stats['frames']} frames, "
        f"{stats['gaps']} missing"
    )
    assert cmds >= 4 * 50 * 0.8
    assert stats["frames"] >= 80  # 2 s at 50 Hz, less what came before it subscribed
    assert stats["gaps"] == 0


def test_the_router_killed_the_guards_deadman_stops_every_robot_until_a_go(
    healthy: Chain,
) -> None:
    """The children are peers that also listen on loopback (``child_args``): once the router
    has told them of each other, frames and commands go peer to peer, so a dead router stops
    none of them. But the router holds the e-stop latch (fleet.live.latch), and a guard that
    hears no latch for its ``--link-timeout`` (0.5 s) cannot know whether a stop was sent:
    it zeroes its base and disarms (the deadman; "losing the stop signal is itself a stop").
    The restarted router's latch is empty, so the guards hear it again but stay disarmed until
    a ``fleet go``; then every robot drives again. The peers link to the restarted router by
    themselves (zenoh retries its ``connect`` endpoints: 1 s, then doubling up to 4 s)."""
    chain = healthy
    killed = time.time()
    chain.router.kill()
    time.sleep(2.0)
    window = time.time() - (killed + 0.5)
    frames_during = chain.frames_since(killed + 0.5)
    zero_at = {r: chain.first_zero_after(r, killed) for r in ROBOTS}
    still = killed + DEFAULT_LINK_TIMEOUT + 0.5  # the deadman, with room for a loaded machine
    driving_after = {r: chain.drives(r, still) for r in ROBOTS}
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
        f"{max((t or math.inf) - killed for t in zero_at.values()):.2f} s after it at the "
        f"latest; restarted: a new client connected after {opened:.1f} s and got frames "
        f"through it {through:.1f} s after the restart, tokens {sorted(robots)}"
    )
    assert frames_during >= 0.8 * 50 * window
    assert all(t is not None and t - killed <= still - killed for t in zero_at.values()), zero_at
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
    fleet = unique_fleet("occl")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    procs.start("-m", "fleet", "router", "--listen", endpoint, "--no-multicast-scouting")
    config = zenoh_config(
        mode="peer", connect=[endpoint], listen=["tcp/127.0.0.1:0"], multicast_scouting=False
    )
    common = child_args(endpoint, fleet)
    robot = "r3"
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

        def active() -> list[str] | None:
            samples = frames.samples()
            return fdec.decode(samples[-1].payload).active if samples else None

        def desired(r: str, since: float) -> list[tuple[float, float]]:
            key = keys.telemetry(fleet, r)
            return [
                tdec.decode(s.payload).desired
                for s in telemetry.samples()
                if s.key == key and s.at >= since and tdec.decode(s.payload).status == "ok"
            ]

        try:
            wait_until(lambda: active() == list(ROBOTS), START, "every robot active")
            time.sleep(0.5)
            others = [r for r in ROBOTS if r != robot]
            before = {r: desired(r, time.time() - 0.3)[-1] for r in others}
            hidden_at = time.time()
            feed.hidden = {robot}
            wait_until(lambda: robot not in (active() or []), 10.0, f"{robot} out of the set")
            left = time.time() - hidden_at
            out = active()
            time.sleep(0.5)
            during = {r: desired(r, time.time() - 0.3)[-1] for r in others}
            wait_until(lambda: time.time() - hidden_at >= 5.0, 10.0, "5 s of occlusion")
            shown_at = time.time()
            feed.hidden = set()
            wait_until(lambda: robot in (active() or []), 10.0, f"{robot} back in the set")
            back = time.time() - shown_at
            time.sleep(0.5)
            after = {r: desired(r, time.time() - 0.3)[-1] for r in others}
        finally:
            feed.close()
    moved = max(math.dist(before[r], during[r]) for r in others)
    returned = max(math.dist(before[r], after[r]) for r in others)
    print(
        f"FIGURE occluded 5 s: {robot} left the active set {left:.2f} s after its first "
        f"occluded frame (--drop-after {DROP_AFTER} s), active {out}; the others' slots "
        f"moved up to {moved:.3f} m (formation of 3); back in the set {back * 1e3:.0f} ms after "
        f"it was seen again, the slots back within {returned:.4f} m"
    )
    assert out == [r for r in ROBOTS if r != robot]
    assert DROP_AFTER - 0.1 <= left <= DROP_AFTER + 0.5
    assert moved > 0.05  # the others re-formed without it
    assert back <= 0.5
    assert returned < 0.01

"""The secured router on loopback (issue 13): mutual TLS and the access control deny what they
must, against real processes (``fleet router --tls``, ``robot-guard``, ``robot-agent``, ``fleet
stop``) and sessions that show each member's own certificate.

Every denial runs twice, against two routers made from the same ``fleet keys init``:

- ``secured``: ``DIR/router.json5`` as written; the message must not get through;
- ``loosened``: the same file with the one rule that denies it removed (``default_permission``
  ``"allow"`` for the access control; the other CA trusted too, or mutual TLS off, for the
  handshake); the same message must get through, seen by the same observers.

So each denial test is shown to fail when its rule is gone: what it watches does see the
message when the router lets it pass. Each positive control (the agent's own command, the
bridge's frame, the operator's stop) runs on both routers too.

Two denials are of the handshake (a session with no certificate; another CA's certificate), the
others of the access control: ``agent-r2`` putting ``robots/r1/cmd`` (watched by the recorder,
the guard's ``forwarded`` count, the sim's own subscription of the bases and r1's pose in the
real sim), a ``mocap/frame`` from the sim or ``agent-r1`` (a real ``robot-agent r2`` would
answer it with telemetry), an e-stop from the bridge (the guard stays armed), and who may ask
the guards' state.

For the whole module: one ``fleet keys init`` of deploy/scenarios/pair.toml and a second one
(another CA); three routers (``secured``, ``loosened``, and ``nomtls`` for the no-certificate
case: mutual TLS off); on each of the first two a ``sim``, a ``robot-guard r1`` and a
``robot-agent r2``, all with ``--tls``, started in parallel (Python's imports are the slow part).
An ``agent-r1`` session holds r1's liveliness token, so guard r1 passes r1's commands on once
armed.
"""

from __future__ import annotations

import contextlib
import json
import math
import re
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import msgspec
import pytest
import zenoh

from fleet.node.zsession import matching, zenoh_config
from fleet.security import keydir, names
from fleet.security.keydir import CA_CERT, ROUTER_CONFIG
from fleet.security.member import MemberFiles, member_files
from fleet.wire import keys
from fleet.wire.messages import (
    ENCODING,
    Command,
    EStop,
    Frame,
    GuardState,
    Telemetry,
    encode,
)
from lab.live.estop import make_estop, send
from tests.conftest import Recorder, never_within
from tests.live.procs import (
    ROOT,
    Processes,
    free_port,
    open_when_up,
    unique_fleet,
    wait_for,
)

PAIR = ROOT / "deploy" / "scenarios" / "pair.toml"  # robots r1..r4
START = 30.0  # s for a process to start and be seen (generous: 2 cores, other tests)
# s a denied message is given to show up anyway: a window of nothing, so each test also shows,
# in the same run, that an allowed message on the same way arrives within it (the control)
QUIET = 2.0
ARRIVES = 5.0  # s an allowed message is given to arrive
MOVED = 0.005  # m: r1 driven at 0.1 m/s for the guard's 0.25 s goes ~25 mm in the sim

Variant = Literal["secured", "loosened"]
VARIANTS: tuple[Variant, ...] = ("secured", "loosened")


@dataclass
class Router:
    """One ``fleet router --tls`` and the sessions the tests open to it, one per member."""

    keys: Path
    endpoint: str
    sessions: dict[str, zenoh.Session] = field(default_factory=dict)
    closing: contextlib.ExitStack = field(default_factory=contextlib.ExitStack)

    def config(self, cn: str) -> zenoh.Config:
        return zenoh_config(connect=[self.endpoint], tls=member_files(self.keys, cn))

    def session(self, cn: str) -> zenoh.Session:
        """Member ``cn``'s session (its own certificate), opened once."""
        if cn not in self.sessions:
            opened = open_when_up(self.config(cn), timeout=START)
            self.sessions[cn] = self.closing.enter_context(opened)
        return self.sessions[cn]


class Truth:
    """Robot r1's newest pose in the real sim's ``sim/truth``, as the recorder sees it."""

    def __init__(self, session: zenoh.Session, fleet: str) -> None:
        self._decoder = msgspec.msgpack.Decoder(Frame)
        self._lock = threading.Lock()
        self.pose: tuple[float, float] | None = None
        self.frame = (-1, 0.0)  # the newest frame's seq and stamp
        self.changed_at = time.monotonic()  # when r1 last moved
        self._sub = session.declare_subscriber(keys.truth(fleet), self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        frame = self._decoder.decode(sample.payload.to_bytes())
        with self._lock:
            self.frame = (frame.seq, frame.stamp)
        for body in frame.bodies:
            if body.id == "r1":
                with self._lock:
                    if (body.x, body.y) != self.pose:
                        self.pose, self.changed_at = (body.x, body.y), time.monotonic()

    def still(self) -> bool:
        """Whether r1 has not moved for a while (0.3 s)."""
        with self._lock:
            return time.monotonic() - self.changed_at > 0.3

    def now(self) -> tuple[float, float]:
        with self._lock:
            assert self.pose is not None, "no sim/truth yet"
            return self.pose

    def mark(self) -> tuple[int, float]:
        """A command's frame: the newest the sim made (the sim refuses one ahead of its frames,
        and its seq, growing at 50 Hz, tells one test command from another)."""
        with self._lock:
            return self.frame

    def moved_from(self, pose: tuple[float, float]) -> float:
        """How far (m) r1 is now from ``pose``."""
        x, y = self.now()
        return math.hypot(x - pose[0], y - pose[1])


@dataclass
class Secured:
    """What the module runs: the routers by variant (and ``nomtls``, for the handshake alone),
    the other CA's key directory, the fleet name, the started processes."""

    fleet: str
    routers: dict[str, Router]
    other_ca: Path
    procs: Processes
    # Observers on each ACL router (by variant): what the sim receives (the guards' base
    # commands), what the recorder sees of r1's commands and r2's telemetry.
    bases: dict[str, Recorder] = field(default_factory=dict)
    cmds: dict[str, Recorder] = field(default_factory=dict)
    telemetry: dict[str, Recorder] = field(default_factory=dict)
    truth: dict[str, Truth] = field(default_factory=dict)


def _rewrite(directory: Path, port: int, edit: dict[str, object]) -> None:
    """Listen on ``port``; set each ``a/b/c`` path of ``edit`` in ``directory``'s router.json5."""
    path = directory / ROUTER_CONFIG
    config = json.loads(path.read_text())
    config["listen"]["endpoints"] = [f"tls/127.0.0.1:{port}"]
    for where, value in edit.items():
        *parents, last = where.split("/")
        node = config
        for part in parents:
            node = node[part]
        node[last] = value
    path.write_text(json.dumps(config, indent=2))


def _copy(source: Path, target: Path, port: int, edit: dict[str, object]) -> Path:
    shutil.copytree(source, target)
    _rewrite(target, port, edit)
    return target


def _start_router(procs: Processes, directory: Path, port: int) -> Router:
    endpoint = f"tls/127.0.0.1:{port}"
    procs.start(
        "-m", "fleet", "router", "--tls", str(directory), "--listen", endpoint,
        "--no-multicast-scouting",  # DIR/router.json5 leaves it on: off beside other tests
    )  # fmt: skip
    return Router(directory, endpoint)


@pytest.fixture(scope="module")
def secured(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Secured]:
    base = tmp_path_factory.mktemp("security")
    fleet = unique_fleet("sec")
    ports = {name: free_port() for name in ("secured", "loosened", "nomtls")}
    strict = base / "secured"
    keydir.init(strict, PAIR, fleet=fleet, listen=f"tls/127.0.0.1:{ports['secured']}")
    other = base / "other"
    keydir.init(other, PAIR, fleet=fleet)
    # The loosened router trusts both CAs, and allows what no rule allows.
    trusted = base / "both-cas.pem"
    trusted.write_bytes((strict / CA_CERT).read_bytes() + (other / CA_CERT).read_bytes())
    loose = _copy(
        strict,
        base / "loosened",
        ports["loosened"],
        {
            "access_control/default_permission": "allow",
            "transport/link/tls/root_ca_certificate": str(trusted),
        },
    )
    nomtls = _copy(
        strict, base / "nomtls", ports["nomtls"], {"transport/link/tls/enable_mtls": False}
    )
    scenario = base / "pair.toml"  # the sim runs longer than the module
    text = PAIR.read_text()
    assert "duration = 60.0" in text
    scenario.write_text(text.replace("duration = 60.0", "duration = 600.0"))
    procs = Processes()
    routers: dict[str, Router] = {}
    state = Secured(fleet, routers, other, procs)

    def end() -> None:
        for router in routers.values():
            router.closing.close()
        procs.close()

    try:
        routers["secured"] = _start_router(procs, strict, ports["secured"])
        routers["loosened"] = _start_router(procs, loose, ports["loosened"])
        routers["nomtls"] = _start_router(procs, nomtls, ports["nomtls"])
        for variant in VARIANTS:
            router = routers[variant]
            router.session(names.RECORDER)  # the router is up
            flags = ("--tls", str(router.keys), "--connect", router.endpoint, "--fleet", fleet)
            procs.start("-m", "sim", str(scenario), *flags)
            for program, robot in (("robot_guard", "r1"), ("robot_agent", "r2")):
                procs.start("-m", program, str(PAIR), "--robot", robot, *flags)
        for variant in VARIANTS:
            router = routers[variant]
            recorder = router.session(names.RECORDER)
            state.bases[variant] = Recorder(router.session(names.SIM), keys.all_bases(fleet))
            state.cmds[variant] = Recorder(recorder, keys.cmd(fleet, "r1"))
            state.telemetry[variant] = Recorder(recorder, keys.telemetry(fleet, "r2"))
            state.truth[variant] = Truth(recorder, fleet)
            # r1's agent, as far as its guard can tell: the token of an agent-r1 session.
            agent = router.session(names.agent("r1"))
            token = agent.liveliness().declare_token(keys.alive(fleet, "r1"))
            router.closing.enter_context(token)
        for variant in VARIANTS:
            _wait_until_running(state, variant)
    except BaseException:
        for p in procs:  # why the start failed
            print(f"--- {' '.join(p.args)}\n{p.output()}")
        end()
        raise
    try:
        yield state
    finally:
        end()


def _wait_until_running(state: Secured, variant: Variant) -> None:
    """Until guard r1 answers the operator and agent r2's telemetry reaches the recorder."""
    wait_for(lambda: guard_state(state, variant) is not None, START, f"guard r1 ({variant})")
    wait_for(lambda: len(state.telemetry[variant]) > 0, START, f"agent r2 ({variant})")
    wait_for(lambda: state.truth[variant].pose is not None, START, f"the sim ({variant})")


@pytest.fixture(autouse=True)
def _logs_on_failure(request: pytest.FixtureRequest, secured: Secured) -> Iterator[None]:
    """On a failed test, the output of the module's processes so far."""
    yield
    report = getattr(request.node, "rep_call", None)
    if report is not None and report.failed:
        for p in secured.procs:
            print(f"--- {' '.join(p.args)}\n{p.output()}")


def guard_state(state: Secured, variant: str) -> GuardState | None:
    """Guard r1's state, asked from the operator's session (the only member that may ask)."""
    decoder = msgspec.msgpack.Decoder(GuardState)
    operator = state.routers[variant].session(names.OPERATOR)
    for reply in operator.get(keys.guard(state.fleet, "r1"), timeout=1.0):
        if reply.ok is not None:
            return decoder.decode(reply.ok.payload.to_bytes())
    return None


def current(state: Secured, variant: str) -> GuardState:
    found = guard_state(state, variant)
    assert found is not None, f"guard r1 on the {variant} router did not answer"
    return found


def put(session: zenoh.Session, key: str, payload: bytes) -> None:
    """Put ``payload`` on ``key`` once this session knows a subscriber there (a client sends
    nothing before: a message left unsent would pass for one the router dropped)."""
    with session.declare_publisher(key, encoding=zenoh.Encoding(ENCODING)) as publisher:
        wait_for(lambda: matching(publisher), START, f"a subscriber of {key}")
        publisher.put(payload)


def arm(state: Secured, variant: Variant) -> None:
    operator = state.routers[variant].session(names.OPERATOR)
    outcome = send(operator, state.fleet, make_estop(False, ["r1"], "test"), timeout=START)
    assert outcome.confirmed() == ["r1"], outcome.lines()


# a. and b.: the handshake.


def no_certificate(endpoint: str, ca: Path) -> zenoh.Config:
    """A client that trusts the fleet's CA but shows no certificate of its own."""
    config: zenoh.Config = zenoh.Config()
    config.insert_json5("mode", json.dumps("client"))
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(ca)))
    return config


def opens(config: zenoh.Config) -> bool:
    """Whether a client session opens with ``config``; it is closed again at once."""
    began = time.monotonic()
    try:
        with zenoh.open(config):
            return True
    except zenoh.ZError:
        assert time.monotonic() - began < 10.0  # refused in bounded time, not hung
        return False


@pytest.mark.parametrize(("router", "expected"), [("secured", False), ("nomtls", True)])
def test_a_session_without_a_certificate_cannot_open(
    secured: Secured, router: str, expected: bool
) -> None:
    r = secured.routers[router]
    assert opens(no_certificate(r.endpoint, r.keys / CA_CERT)) is expected
    assert opens(r.config(names.RECORDER))  # a member's certificate opens on both


@pytest.mark.parametrize("variant", VARIANTS)
def test_a_certificate_of_another_ca_is_refused(secured: Secured, variant: Variant) -> None:
    r = secured.routers[variant]
    # The other fleet's agent-r1, trusting this fleet's CA (so the router's certificate is
    # fine to the client): only the router can refuse it.
    other = secured.other_ca
    forged = MemberFiles(r.keys / CA_CERT, other / "agent-r1.pem", other / "agent-r1.key")
    config = zenoh_config(connect=[r.endpoint], tls=forged)
    assert opens(config) is (variant == "loosened")
    assert opens(r.config(names.agent("r1")))


# c.: another robot's command.


def driving(frame: tuple[int, float]) -> bytes:
    """A command for ``frame`` (its seq and stamp: the sim's, so not ahead of its frames)."""
    seq, stamp = frame
    return encode(Command(seq=seq, stamp=stamp, frame_seq=seq, v=0.1, w=0.2, sent=time.time()))


def seen(recorder: Recorder, kind: type[Command], frame_seq: int) -> bool:
    return any(c.frame_seq == frame_seq and c.v != 0.0 for c in recorder.decoded(kind))


@pytest.mark.parametrize("variant", VARIANTS)
def test_agent_r2_cannot_command_r1(secured: Secured, variant: Variant) -> None:
    router, fleet = secured.routers[variant], secured.fleet
    bases, cmds = secured.bases[variant], secured.cmds[variant]
    arm(secured, variant)
    wait_for(lambda: current(secured, variant).zero in ("", "timeout"), START, "r1 armed, agent up")
    before = current(secured, variant).forwarded

    truth = secured.truth[variant]
    wait_for(truth.still, ARRIVES, "r1 standing still in the sim")

    rogue_frame = truth.mark()
    rogue = rogue_frame[0]
    pose = truth.now()
    put(router.session(names.agent("r2")), keys.cmd(fleet, "r1"), driving(rogue_frame))
    if variant == "secured":
        never_within(
            lambda: seen(cmds, Command, rogue) or seen(bases, Command, rogue),
            QUIET,
            "agent-r2's command reached a subscriber of r1/cmd or r1/base",
        )
        assert current(secured, variant).forwarded == before, "the guard forwarded it"
        assert not seen(bases, Command, rogue), "the sim's subscription got it from the guard"
        assert truth.moved_from(pose) == 0.0, "r1 moved in the sim"
    else:  # the rule gone: the very same put drives r1's base, and r1 in the sim
        wait_for(lambda: seen(bases, Command, rogue), QUIET, "agent-r2's command on r1/base")
        assert seen(cmds, Command, rogue)
        wait_for(lambda: truth.moved_from(pose) > MOVED, ARRIVES, "r1 moving in the sim")

    wait_for(lambda: truth.mark()[0] > rogue, ARRIVES, "a newer frame than the rogue's")
    own_frame = truth.mark()  # the positive control: r1's own agent drives it
    own = own_frame[0]
    pose = truth.now()
    put(router.session(names.agent("r1")), keys.cmd(fleet, "r1"), driving(own_frame))
    wait_for(lambda: seen(bases, Command, own), QUIET, "agent-r1's command on r1/base")
    assert current(secured, variant).forwarded > before
    wait_for(lambda: truth.moved_from(pose) > MOVED, ARRIVES, "r1 moving in the sim")
    if variant == "secured":  # and not merely late: still not there after the control's
        assert not seen(cmds, Command, rogue)
        assert not seen(bases, Command, rogue)


# d.: a rogue frame.


def frame(seq: int) -> bytes:
    now = time.time()
    return encode(Frame(seq=seq, stamp=now, bodies=[], sent=now))


def answered(recorder: Recorder, seq: int) -> bool:
    return any(t.frame_seq == seq for t in recorder.decoded(Telemetry))


@pytest.mark.parametrize("rogue", [names.SIM, names.agent("r1")])
@pytest.mark.parametrize("variant", VARIANTS)
def test_a_frame_from_anyone_but_the_bridge_never_reaches_an_agent(
    secured: Secured, variant: Variant, rogue: str
) -> None:
    router, fleet = secured.routers[variant], secured.fleet
    telemetry = secured.telemetry[variant]
    fake = 10 * int(time.time() * 100)  # newer than any frame the agent saw
    put(router.session(rogue), keys.frame(fleet), frame(fake))
    if variant == "secured":
        never_within(
            lambda: answered(telemetry, fake), QUIET, f"robot-agent r2 answered {rogue}'s frame"
        )
    else:
        wait_for(lambda: answered(telemetry, fake), QUIET, f"r2's answer to {rogue}'s frame")

    real = fake + 1  # the positive control: the bridge's frame is answered within the window
    put(router.session(names.BRIDGE), keys.frame(fleet), frame(real))
    wait_for(lambda: answered(telemetry, real), QUIET, "r2's answer to the bridge's frame")
    if variant == "secured":  # and not merely late
        assert not answered(telemetry, fake)


# The guards' state: asked by whom it concerns only.


def answers(session: zenoh.Session, key: str) -> list[str]:
    """The robots whose guards answer a query on ``key`` from ``session``."""
    decoder = msgspec.msgpack.Decoder(GuardState)
    replies = session.get(key, timeout=1.0)
    return sorted(decoder.decode(r.ok.payload.to_bytes()).robot for r in replies if r.ok)


@pytest.mark.parametrize("variant", VARIANTS)
def test_an_agent_and_the_bridge_may_ask_the_guards_at_start(
    secured: Secured, variant: Variant
) -> None:
    """robot-agent asks its own guard, mocap-bridge every guard, once at start (without an
    answer they drive, resp. count robots active, for up to a second on a stale view)."""
    router, fleet = secured.routers[variant], secured.fleet
    assert answers(router.session(names.agent("r1")), keys.guard(fleet, "r1")) == ["r1"]
    assert answers(router.session(names.BRIDGE), keys.all_guards(fleet)) == ["r1"]
    # Another robot's agent, or the recorder, is not answered (no rule allows them to ask).
    expected = [] if variant == "secured" else ["r1"]
    assert answers(router.session(names.agent("r2")), keys.guard(fleet, "r1")) == expected
    assert answers(router.session(names.RECORDER), keys.all_guards(fleet)) == expected


# e.: the e-stop.


def fleet_cli(router: Router, fleet: str, *args: str) -> subprocess.CompletedProcess[str]:
    argv = [sys.executable, "-m", "fleet", *args, "--tls", str(router.keys)]
    argv += ["--connect", router.endpoint, "--fleet", fleet, "--timeout", "5"]
    return subprocess.run(argv, capture_output=True, text=True, timeout=60, cwd=ROOT, check=False)


@pytest.mark.parametrize("variant", VARIANTS)
def test_only_the_operator_can_stop_the_fleet(secured: Secured, variant: Variant) -> None:
    router, fleet = secured.routers[variant], secured.fleet
    go = fleet_cli(router, fleet, "go")
    assert go.returncode == 0, go.stdout + go.stderr
    assert re.fullmatch(r"r1: armed \(guard: \w+, 'go'\)\n", go.stdout), go.stdout
    assert current(secured, variant).armed

    rogue = time.time_ns()
    stop = EStop(seq=rogue, stamp=rogue / 1e9, engaged=True, why="rogue", sent=rogue / 1e9)
    put(router.session(names.BRIDGE), keys.estop(fleet), encode(stop))
    if variant == "secured":
        never_within(
            lambda: (
                current(secured, variant).estop_seq >= rogue or not current(secured, variant).armed
            ),
            QUIET,
            "the bridge's e-stop reached the guard",
        )
        # The control: the operator's own stop, put the same way, is applied within the window.
        own = time.time_ns()
        stop = EStop(seq=own, stamp=own / 1e9, engaged=True, why="operator", sent=own / 1e9)
        put(router.session(names.OPERATOR), keys.estop(fleet), encode(stop))
        wait_for(lambda: not current(secured, variant).armed, QUIET, "the operator's stop")
        assert current(secured, variant).estop_seq == own
    else:
        wait_for(lambda: not current(secured, variant).armed, QUIET, "the bridge's stop")
        assert current(secured, variant).estop_seq == rogue

    stopped = fleet_cli(router, fleet, "stop", "--why", "operator")  # the operator's
    assert stopped.returncode == 0, stopped.stdout + stopped.stderr
    assert stopped.stdout.splitlines() == ["r1: stopped (guard: estopped, 'operator')"]
    state = current(secured, variant)
    assert (state.armed, state.zero, state.why) == (False, "estopped", "operator")

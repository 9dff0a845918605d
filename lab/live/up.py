"""``fleet up``: the whole fleet as separate processes on one machine, for one scenario.

The details are in docs/runtime.md, "What `fleet up` runs".
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import msgspec
import numpy as np
import zenoh

from fleet.config.bind import control_params
from fleet.config.loader import load_scenario
from fleet.config.paths import TargetPaths, frame_times, robot_poses
from fleet.config.schema import Scenario
from fleet.control.agent import first_frame_slots
from fleet.node import exits
from fleet.node.loop import StopFlag
from fleet.node.realtime import flags
from fleet.node.zsession import (
    QUICK,
    child_args,
    matching,
    open_session,
    secure_files,
    zenoh_config,
)
from fleet.security import keydir, names
from fleet.security.member import MemberFiles
from fleet.security.names import tls_endpoint
from fleet.wire import keys
from lab.eval.metrics import FrameMeter
from lab.eval.series import FILE_NAME as SERIES_NAME
from lab.eval.series import SUMMARY_NAME
from lab.live.estop import make_estop, send
from lab.live.monitor import FlowLog, LiveReport, frame_arrays, live_report, run_meter
from lab.live.progress import Progress
from lab.live.router import cannot_listen
from lab.live.watchdog import Watchdog
from lab.viz.plots import summary_figure

NAME = "fleet up"
_RECORDER_GRACE = 20.0  # s the recorder gets to write the end of its file
RRD_NAME = "run.rrd"
KEYS_NAME = "keys"  # the key directory of a --secure run, in its output folder
_COMMAND_WAIT = 0.05  # s of wall time the sim waits, per frame, for the agents' commands
COMMAND_WAIT = _COMMAND_WAIT
RECORD_STATS_NAME = "record.json"  # what the recorder recorded, and its CPU share
_BACKOFF = (0.5, 1.0, 2.0, 5.0)  # s before each restart of a failed agent
_ARM_TIMEOUT = 20.0  # s the guards get to confirm that they are armed
# s each of the bridge, the agents, the guards and the recorder gets to come up (each a Python
# process that imports numpy, zenoh, ...: 2 per robot start at once, and a loaded 2-core
# machine took over 20 s for the bridge with 5 robots)
_START_WAIT = 60.0
ARM_WHY = "fleet up"  # the ``why`` of the release that arms the fleet at start
# s without a keep-alive from a guard's clock loop before it is killed as hung: the guard unit's
# WatchdogSec (deploy/systemd/fleet-guard@.service)
WATCHDOG_PERIOD = 1.0

log = logging.getLogger(__name__)

COMPLETED = "completed"
INTERRUPTED = "interrupted"


@dataclass(frozen=True)
class Ending:
    """How a run ended: fleet up's exit status and, for report.json's ``ended`` and the last
    line, ``"completed"``, ``"interrupted"`` or ``"failed: <what died>"``."""

    code: int
    why: str

    @classmethod
    def failed(cls, what: str) -> Ending:
        return cls(exits.FAILURE, f"failed: {what}")


_DONE = Ending(exits.OK, COMPLETED)
_STOPPED = Ending(exits.INTERRUPTED, INTERRUPTED)


class RouterDiedError(Exception):
    """The router ``fleet up`` started exited before it listened (its status)."""


@dataclass
class Child:
    """One process ``fleet up`` started, in its own process group (pgid = pid)."""

    name: str
    argv: list[str]
    essential: bool  # its death ends the run
    grace: float = 3.0  # s it gets to exit after SIGINT before it is killed
    proc: subprocess.Popen[bytes] | None = None
    restarts: int = 0
    restart_at: float | None = None
    watchdog: Watchdog | None = None  # runs it with NOTIFY_SOCKET and WATCHDOG_USEC of its own

    def start(self) -> None:
        env = None
        if self.watchdog is not None:
            self.watchdog.started(self.name)
            env = {**os.environ, **self.watchdog.env(self.name)}
        self.proc = subprocess.Popen(self.argv, start_new_session=True, env=env)

    def poll(self) -> int | None:
        return None if self.proc is None else self.proc.poll()

    def signal(self, signum: int) -> None:
        if self.proc is not None and self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):  # exited meanwhile
                os.killpg(self.proc.pid, signum)


@dataclass
class Fleet:
    children: list[Child] = field(default_factory=list)
    watchdog: Watchdog | None = None  # the guards'

    def kill_hung(self, restart: str) -> None:
        """The children the watchdog finds silent for its period: each killed by pid (SIGKILL,
        as systemd's watchdog does), said, and with ``restart`` = ``on-failure`` started again
        at once (a hung guard's base has had no command since it hung); else its exit is
        reported as any other's."""
        if self.watchdog is None:
            return
        period = self.watchdog.period
        for name in self.watchdog.poll(time.monotonic()):
            child = next((c for c in self.children if c.name == name), None)
            if child is None or child.proc is None or child.poll() is not None:
                continue  # it exited meanwhile: the exit is reported as such
            pid = child.proc.pid
            log.error(f"{name} hung: no watchdog keep-alive for {period:g} s; killing pid {pid}")
            child.signal(signal.SIGKILL)
            child.proc.wait(5.0)
            if restart == "on-failure":
                child.restarts += 1
                child.start()
                log.warning(f"restarted {name} after its hang: it is disarmed until fleet go")
            else:
                log.warning(f"{name} was killed as hung; not restarted (--restart never)")
                child.restart_at = float("inf")  # its exit is said: not again

    def dead(self) -> Child | None:
        """The first essential child that has exited, if any."""
        return next((c for c in self.children if c.essential and c.poll() is not None), None)

    def stop(self, waves: list[list[Child]]) -> None:
        """End the children wave by wave (sim; bridge and agents; recorder; router): SIGINT to
        each child of a wave, then SIGKILL what is left of it after its grace."""
        for wave in waves:
            for child in wave:
                child.signal(signal.SIGINT)
            start = time.monotonic()
            for child in wave:
                if child.proc is None:
                    continue
                try:
                    child.proc.wait(max(start + child.grace - time.monotonic(), 0.05))
                except subprocess.TimeoutExpired:
                    log.warning(f"{child.name} did not stop in {child.grace:.0f} s: killing it")
                    child.signal(signal.SIGKILL)
                    child.proc.wait(5.0)


def _python(module: str, *args: str) -> list[str]:
    return [sys.executable, "-m", module, *args]


def _hosts(
    role: str,
    module: str,
    ids: Sequence[str],
    per_process: int,
    scenario_path: str,
    *,
    speed: float,
    common: Sequence[str],
) -> dict[str, Child]:
    """Each robot's ``role`` process (``agent`` or ``guard``): one per robot, or with
    ``per_process`` K > 1 one for each K robots in the team's order, that robot's entry the
    process of its group (``agent r1,r2,r3``)."""
    children: dict[str, Child] = {}
    for first in range(0, len(ids), per_process):
        group = ids[first : first + per_process]
        robot_flags = [flag for rid in group for flag in ("--robot", rid)]
        child = Child(
            f"{role} {','.join(group)}",
            _python(module, scenario_path, *robot_flags, "--speed", str(speed), *common),
            essential=False,
        )
        children.update(dict.fromkeys(group, child))
    return children


def _unique(children: dict[str, Child]) -> list[Child]:
    """The processes of ``children`` (robot id -> process), each once, in order."""
    return list({id(child): child for child in children.values()}.values())


def _open_monitor(
    endpoint: str,
    timeout: float,
    tls: MemberFiles | None = None,
    router: Child | None = None,
) -> zenoh.Session:
    """A session of ``fleet up`` itself: a peer like its children, or with ``tls`` a client of
    the secured router; retried until the router is up, for ``timeout`` s, unless ``router``
    exits first (:class:`RouterDiedError`)."""
    if tls is None:
        config = zenoh_config(
            mode="peer", connect=[endpoint], listen=["tcp/127.0.0.1:0"], multicast_scouting=False
        )
    else:
        config = zenoh_config(connect=[endpoint], tls=tls)

    def still() -> None:
        code = None if router is None else router.poll()
        if code is not None:
            raise RouterDiedError(code) from None

    return open_session(config, wait=timeout, pauses=QUICK, still=still)


def _wait(condition: Callable[[], bool], timeout: float, stop: StopFlag) -> bool:
    """Poll ``condition`` every 20 ms for at most ``timeout`` s, or until stopped."""
    deadline = time.monotonic() + timeout
    while not stop.is_set() and time.monotonic() < deadline:
        if condition():
            return True
        stop.wait(0.02)
    return condition()


def main(
    scenario_path: str,
    *,
    speed: float = 1.0,
    out: Path | None = None,
    listen: str = "tcp/127.0.0.1:7447",
    fleet_name: str = "default",
    restart: str = "never",
    viewer: Sequence[str] = (),
    arm: bool = True,
    secure: bool = False,
    engine: str = "kinematic",
    per_process: int = 1,
    guards_per_process: int | None = None,
    command_wait: float = _COMMAND_WAIT,
    realtime: int | None = None,
) -> int:
    """Run ``scenario_path`` live; the exit status: OK, FAILURE (a process died, a guard did
    not arm, or the router cannot be reached) or INTERRUPTED. ``engine``: the sim's world,
    ``kinematic`` or ``pybullet`` (``fleet-sim --engine``).

    With ``arm``, the guards are armed before the sim starts; without, they stay disarmed (the
    robots stand still, their agents answer ``estopped``) until an operator's ``fleet go``.

    With ``out``, a recorder writes ``out/run.rrd`` (``viewer`` adds ``--spawn`` or
    ``--connect URL`` to it), and the run ends with ``report.json``, ``series.npz`` and
    ``summary.png`` there.

    With ``secure``, every process joins over mutual TLS under the router's access control,
    with keys made afresh in ``out/keys`` (a temporary folder when ``out`` is None).

    With ``per_process`` K > 1 (simulation), the agents run K to a process (``robot-agent
    --robot r1 --robot r2 ...``, robot_agent/host.py) and the guards too, in the team's order;
    not with ``secure`` (a process shows one certificate). Killing one such process (a
    ``[[dropouts]]`` entry kills its robot's process) takes all its robots.
    ``guards_per_process`` groups the guards otherwise (None: as the agents; benchmarks).
    ``command_wait``: the sim's ``--wait-for-commands`` (s; 0: the sim runs at its own rate
    whatever the agents do, as a mocap system does; benchmarks). ``realtime``: the agents'
    ``--realtime`` (their frame-answering threads at that SCHED_FIFO priority,
    :mod:`fleet.node.realtime`; the caller checks that it is allowed).
    """
    scenario = load_scenario(scenario_path)
    guards_k = _checked(speed, per_process, guards_per_process, secure)
    endpoint = tls_endpoint(listen) if secure else listen
    cause = cannot_listen(endpoint)
    if cause is not None:  # before anything starts: no run, no report
        log.error(f"the router cannot listen on {endpoint}: {cause}")
        return exits.FAILURE
    with contextlib.ExitStack() as scratch:
        secured = None
        if secure:
            folder = (
                out / KEYS_NAME
                if out is not None
                else Path(
                    scratch.enter_context(tempfile.TemporaryDirectory(prefix="fleet-up-keys-"))
                )
            )
            secured = _make_keys(folder, scenario_path, fleet_name, listen)
        options = _Options(
            scenario_path=scenario_path,
            scenario=scenario,
            speed=speed,
            out=out,
            listen=listen,
            fleet_name=fleet_name,
            restart=restart,
            viewer=viewer,
            arm=arm,
            secured=secured,
            engine=engine,
            per_process=per_process,
            guards_per_process=guards_k,
            command_wait=command_wait,
            realtime=realtime,
        )
        return _main(options)


def _checked(speed: float, per_process: int, guards_per_process: int | None, secure: bool) -> int:
    """Check :func:`main`'s options (ValueError); the guards' group size."""
    if not speed > 0.0:
        raise ValueError(f"--speed must be > 0, got {speed}")
    if per_process < 1:
        raise ValueError(f"--agents-per-process must be >= 1, got {per_process}")
    guards_k = per_process if guards_per_process is None else guards_per_process
    if guards_k < 1:
        raise ValueError(f"guards_per_process must be >= 1, got {guards_k}")
    if max(per_process, guards_k) > 1 and secure:
        raise ValueError(
            "--agents-per-process > 1 with --secure: each agent and guard is a member with its "
            "own certificate, and a process shows one"
        )
    return guards_k


def _make_keys(folder: Path, scenario_path: str, fleet_name: str, listen: str) -> Secured:
    """A fresh key directory for this run, and the sessions ``fleet up`` itself opens."""
    endpoint = tls_endpoint(listen)
    keydir.init(folder, scenario_path, fleet=fleet_name, listen=endpoint, force=True)
    log.info(f"secure: keys and the router's access control in {folder}")
    return Secured(
        folder,
        endpoint,
        monitor=secure_files(folder, names.RECORDER),
        operator=secure_files(folder, names.OPERATOR),
    )


@dataclass(frozen=True)
class Secured:
    """A secured run's key directory, the router's tls/ endpoint, and the files of ``fleet
    up``'s own two sessions: it watches as the recorder and arms as the operator."""

    folder: Path
    endpoint: str
    monitor: MemberFiles
    operator: MemberFiles


@dataclass(frozen=True)
class _Options:
    """One run's options, as :func:`main` checked them (its parameters; ``secured``: the keys
    of a ``--secure`` run, None otherwise; ``guards_per_process``: the guards' group size)."""

    scenario_path: str
    scenario: Scenario
    speed: float
    out: Path | None
    listen: str
    fleet_name: str
    restart: str
    viewer: Sequence[str]
    arm: bool
    secured: Secured | None
    engine: str = "kinematic"
    per_process: int = 1
    guards_per_process: int = 1
    command_wait: float = _COMMAND_WAIT
    realtime: int | None = None


@dataclass(frozen=True)
class _Children:
    """The processes of one run (``agents`` and ``guards``: robot id -> its process) and the
    :class:`Fleet` that watches the started ones."""

    fleet: Fleet
    router: Child
    bridge: Child
    agents: dict[str, Child]
    guards: dict[str, Child]
    sim: Child
    recorder: Child | None


def _children(options: _Options, common: Sequence[str], watchdog: Watchdog) -> _Children:
    """Every process of the run, not started yet, each child joining with ``common``."""
    secured = options.secured
    scenario_path, speed = options.scenario_path, options.speed
    if secured is None:
        router_flags = ["--listen", options.listen]
    else:
        router_flags = ["--tls", str(secured.folder), "--listen", secured.endpoint]
    router = Child(
        "router",
        _python("fleet", "router", *router_flags, "--no-multicast-scouting"),
        essential=True,
    )
    bridge = Child(
        "bridge",
        _python("mocap_bridge", "--source", "sim", "--team", scenario_path, *common),
        essential=True,
    )
    ids = [r.id for r in options.scenario.robots]
    agents = _hosts(
        "agent",
        "robot_agent",
        ids,
        options.per_process,
        scenario_path,
        speed=speed,
        common=[*common, *flags(options.realtime)],
    )
    guards = _hosts(
        "guard",
        "robot_guard",
        ids,
        options.guards_per_process,
        scenario_path,
        speed=speed,
        common=common,
    )
    wait = options.command_wait  # by default _COMMAND_WAIT, docs/runtime.md: measured at --speed 4
    sim = Child(
        "sim",
        _python(
            "sim",
            scenario_path,
            "--speed",
            str(speed),
            "--start-when-alive",
            "--wait-for-commands",
            f"{wait:.6f}",
            "--engine",
            options.engine,
            *common,
        ),
        essential=True,
    )
    recorder = None if options.out is None else _recorder(options, common)
    for child in _unique(guards):
        child.watchdog = watchdog
    fleet = Fleet([router], watchdog)
    return _Children(fleet, router, bridge, agents, guards, sim, recorder)


def _recorder(options: _Options, common: Sequence[str]) -> Child:
    """The run's ``fleet record``, writing under ``options.out``."""
    assert options.out is not None
    out = options.out
    return Child(
        "recorder",
        _python(
            "fleet",
            "record",
            "--team",
            options.scenario_path,
            "--out",
            str(out / RRD_NAME),
            "--stats",
            str(out / RECORD_STATS_NAME),
            *options.viewer,
            *common,
        ),
        essential=True,
        grace=_RECORDER_GRACE,
    )


def _main(options: _Options) -> int:
    """Start, watch and stop one checked run (:func:`main`); its exit status."""
    stop = StopFlag()
    secured, fleet_name = options.secured, options.fleet_name
    if secured is None:
        common = child_args(options.listen, fleet_name)
        endpoint = options.listen
    else:
        common = [
            "--tls",
            str(secured.folder),
            "--connect",
            secured.endpoint,
            "--fleet",
            fleet_name,
        ]
        endpoint = secured.endpoint
    watchdog = Watchdog(WATCHDOG_PERIOD)
    procs = _children(options, common, watchdog)
    router, fleet, recorder = procs.router, procs.fleet, procs.recorder
    flow = FlowLog()
    if options.out is not None:
        flow.measure(
            options.scenario, options.out
        )  # each frame's row spooled under out/ until the report
    ending = _DONE
    router.start()
    try:
        with contextlib.ExitStack() as sessions:
            session = sessions.enter_context(
                _open_monitor(endpoint, 15.0, secured.monitor if secured else None, router)
            )
            control = session
            if secured is not None:  # the same session, unless it must be another member
                control = sessions.enter_context(
                    _open_monitor(endpoint, 15.0, secured.operator, router)
                )
            ending = _run(options, session, control, flow, procs, stop)
            time.sleep(0.2)  # the last commands in flight
    except RouterDiedError as died:
        ending = Ending.failed(f"router exited with status {died.args[0]} before it listened")
        log.error(f"the router cannot listen on {endpoint}: {ending.why.removeprefix('failed: ')}")
    except zenoh.ZError as err:
        ending = Ending.failed(f"cannot reach the router at {endpoint}: {err}")
        log.error(ending.why.removeprefix("failed: "))
    finally:
        last = [recorder] if recorder is not None else []
        # the guards after the agents (each sends its base a last zero), with the recorder
        fleet.stop(
            [
                [procs.sim],
                [procs.bridge, *_unique(procs.agents)],
                [*_unique(procs.guards), *last],
                [router],
            ]
        )
        watchdog.close()
    flow.settle()
    scenario = options.scenario
    ran = f" after {flow.frames_span / scenario.rate:.1f} of {scenario.duration:g} s of sim time"
    head = f"{ending.why} (exit {ending.code}){ran if flow.frames_span else ''}"
    tail = ""
    if flow.frames_received and options.out is not None:
        tail = _report(options, ending, flow, procs.agents)
    _say_end(ending, head + tail)
    return ending.code


def _report(options: _Options, ending: Ending, flow: FlowLog, agents: dict[str, Child]) -> str:
    """Write report.json, series.npz and summary.png under ``options.out``; the last line's
    words about them."""
    assert options.out is not None
    out, scenario = options.out, options.scenario
    report, series = live_report(
        scenario,
        dataclasses.asdict(control_params(scenario.control).gains),
        flow,
        speed=options.speed,
        restarts={rid: a.restarts for rid, a in agents.items()},
        secure=options.secured is not None,
        ended=ending.why,
        exit_code=ending.code,
    )
    report = msgspec.structs.replace(report, engine=options.engine)  # contacts: the sim's log
    _write(report, out / "report.json")
    series.save(out / SERIES_NAME)
    summary_figure(series, out / SUMMARY_NAME)
    return (
        f"; wrote {out / 'report.json'}: e_g settled {report.e_g_settled:.4f} m, latency "
        f"p50 {report.latency_ms_p50:.2f} ms, p99 {report.latency_ms_p99:.2f} ms, "
        f"{_lost(report)}; {out / RRD_NAME}, {out / SUMMARY_NAME}"
    )


def _lost(report: LiveReport) -> str:
    """What the report could not count, in a few words (``0 frames missed`` when nothing)."""
    missed = sum(report.frames_missed.values())
    words = [f"{missed} frames missed ({report.frames_lost} lost)"]
    if report.refused_messages:
        words.append(f"{report.refused_messages} messages refused")
    if report.late_messages:
        words.append(f"{report.late_messages} late")
    return ", ".join(words)


def _say_end(ending: Ending, line: str) -> None:
    """fleet up's last line: how the run ended first, at the level that fits it."""
    if ending.why == COMPLETED:
        log.info(line)
    elif ending.why == INTERRUPTED:
        log.warning(line)
    else:
        log.error(line)


def _write(report: LiveReport, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(msgspec.json.format(msgspec.json.encode(report), indent=2) + b"\n")


def _run(
    options: _Options,
    session: zenoh.Session,
    control: zenoh.Session,
    flow: FlowLog,
    procs: _Children,
    stop: StopFlag,
) -> Ending:
    """Start the children, arm the fleet and start the sim once they are up, then watch the
    run (:func:`_watch`); how it ended."""
    fleet_name = options.fleet_name
    fleet, agents, guards, recorder = procs.fleet, procs.agents, procs.guards, procs.recorder
    alive: set[str] = set()
    guarded: set[str] = set()
    recording: list[bool] = []

    def on_alive(sample: zenoh.Sample) -> None:
        robot = keys.robot_of(str(sample.key_expr))
        if robot is not None:
            (alive.add if sample.kind == zenoh.SampleKind.PUT else alive.discard)(robot)

    def on_guard(sample: zenoh.Sample) -> None:
        robot = keys.robot_of(str(sample.key_expr))
        if robot is not None:
            (guarded.add if sample.kind == zenoh.SampleKind.PUT else guarded.discard)(robot)

    def on_recorder(sample: zenoh.Sample) -> None:
        recording.append(sample.kind == zenoh.SampleKind.PUT)

    def on_cmd(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        robot = keys.robot_of(key)
        if robot is not None:
            flow.on_command(robot, key, sample.payload.to_bytes())

    def on_telemetry(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        robot = keys.robot_of(key)
        if robot is not None:
            flow.on_telemetry(robot, key, sample.payload.to_bytes())

    def on_frame(sample: zenoh.Sample) -> None:
        flow.on_frame(str(sample.key_expr), sample.payload.to_bytes())

    with (
        session.declare_subscriber(keys.frame(fleet_name), on_frame),
        session.declare_subscriber(keys.all_cmds(fleet_name), on_cmd),
        session.declare_subscriber(keys.all_telemetry(fleet_name), on_telemetry),
        session.liveliness().declare_subscriber(keys.all_alive(fleet_name), on_alive, history=True),
        session.liveliness().declare_subscriber(
            keys.all_guards(fleet_name), on_guard, history=True
        ),
        session.liveliness().declare_subscriber(
            keys.recorder_alive(fleet_name), on_recorder, history=True
        ),
        control.declare_publisher(keys.truth(fleet_name)) as truth_probe,
    ):
        first = [recorder] if recorder is not None else []
        for child in (*first, procs.bridge, *_unique(agents), *_unique(guards)):
            fleet.children.append(child)
            child.start()

        ended = _bring_up(
            options, procs, control, truth_probe, _Seen(alive, guarded, recording), stop
        )
        if ended is not None:
            return ended
        return _watch(options, flow, procs, stop)


@dataclass(frozen=True)
class _Seen:
    """What the run's liveliness subscribers hold: the robots whose agent and whose guard is
    alive, and the recorder's token, each put (True) or deleted (False)."""

    alive: set[str]
    guarded: set[str]
    recording: list[bool]


def _bring_up(
    options: _Options,
    procs: _Children,
    control: zenoh.Session,
    truth_probe: zenoh.Publisher,
    seen: _Seen,
    stop: StopFlag,
) -> Ending | None:
    """Wait for the started children to come up, in turn (the bridge on the truth, the agents,
    the guards), arm the fleet, then wait for the recorder; then start the sim (None), or how
    the start ended."""
    fleet, agents, guards, recorder = procs.fleet, procs.agents, procs.guards, procs.recorder
    alive, guarded, recording = seen.alive, seen.guarded, seen.recording
    ended = _starting(
        fleet,
        stop,
        lambda: matching(truth_probe),
        f"the bridge did not subscribe to the sim's truth in {_START_WAIT:g} s",
    )
    if ended is None:
        ended = _starting(
            fleet,
            stop,
            lambda: alive >= set(agents),
            f"agents not alive after {_START_WAIT:g} s: {_missing(agents, alive)}",
        )
    if ended is None:
        ended = _starting(
            fleet,
            stop,
            lambda: guarded >= set(guards),
            f"guards not alive after {_START_WAIT:g} s: {_missing(guards, guarded)}",
        )
    if ended is None:
        ended = _arm_at_start(options, control, list(guards), stop)
    if ended is None and recorder is not None:
        ended = _starting(
            fleet,
            stop,
            lambda: bool(recording and recording[-1]),
            f"the recorder did not subscribe in {_START_WAIT:g} s",
        )
    if ended is not None:
        return ended
    fleet.children.append(procs.sim)
    procs.sim.start()
    log.info(
        f"{options.scenario.name}: {len(agents)} agents, {options.scenario.duration:.0f} s "
        f"of sim time at {options.speed:g}x",
    )
    return None


def _starting(
    fleet: Fleet, stop: StopFlag, condition: Callable[[], bool], what: str
) -> Ending | None:
    """None once ``condition`` holds; else how the start ended: interrupted, an essential
    process dead (at once, not after the wait), or ``what`` timed out."""
    if _wait(lambda: condition() or fleet.dead() is not None, _START_WAIT, stop):
        died = fleet.dead()
        if died is None:
            return None
        return _died(died)
    if stop.is_set():
        return _STOPPED
    log.error(what)
    return Ending.failed(what)


def _arm_at_start(
    options: _Options, control: zenoh.Session, guards: list[str], stop: StopFlag
) -> Ending | None:
    """With ``options.arm``, arm the ``guards``' robots (:func:`_arm`): None once they all are,
    else how the start ended; without, say that they stay stopped."""
    if not options.arm:
        log.info("not armed (--no-arm): the robots stay stopped until fleet go")
        return None
    unarmed = _arm(control, options.fleet_name, guards, stop)
    if stop.is_set():
        return _STOPPED
    if unarmed:
        what = f"guards not armed after {_ARM_TIMEOUT:g} s: {', '.join(unarmed)}"
        log.error(what)
        return Ending.failed(what)
    log.info(f"armed {len(guards)} guards")
    return None


def _watch(options: _Options, flow: FlowLog, procs: _Children, stop: StopFlag) -> Ending:
    """Watch the started run until the sim ends, it is stopped, an essential process dies or
    the sim overruns its time: the dropouts played, the progress line drawn, hung guards
    killed and exited robot processes restarted as ``options.restart`` says; how it ended."""
    scenario, fleet, sim = options.scenario, procs.fleet, procs.sim
    deadline = time.monotonic() + scenario.duration / options.speed + 60.0
    progress = Progress()
    meter = run_meter(scenario, _start_slots(scenario))
    dropouts = Dropouts(scenario, procs.agents)
    while True:
        flow.pump()
        newest = flow.newest_frame()
        if newest is not None:
            dropouts.at(newest.stamp)
        if progress.enabled:
            _show(progress, scenario, flow, meter, list(procs.agents))
        if stop.wait(0.05):
            progress.done()
            log.warning("interrupted: stopping everything")
            return _STOPPED
        code = sim.poll()
        if code is not None:
            progress.done()
            if code == exits.OK:
                return _DONE
            return _died(sim)
        fleet.kill_hung(options.restart)
        for child in fleet.children:
            code = child.poll()
            if code is None or child is sim:
                continue
            if child.essential:
                return _died(child)
            _robot_process_exited(child, code, options.restart)
        if time.monotonic() > deadline:
            log.error("the sim did not finish in time: stopping everything")
            return Ending.failed("the sim did not finish in time")


def _died(child: Child) -> Ending:
    """An essential ``child`` has exited: say so; the run failed."""
    what = f"{child.name} exited with status {child.poll()}"
    log.error(f"{what}: stopping everything")
    return Ending.failed(what)


def _missing(wanted: dict[str, Child], present: set[str]) -> str:
    return ", ".join(sorted(set(wanted) - present))


class Dropouts:
    """The scenario's ``[[dropouts]]``, live: at ``start`` (sim time) the robot's agent is
    killed (``kill -9``, as a crash would), at ``end`` started again. The guard, the bridge and
    the other agents then do what they do for a real crash: zero at the base, the robot out of
    the active set, the others re-form (``fleet eval`` plays the same table in lockstep)."""

    def __init__(self, scenario: Scenario, agents: dict[str, Child]) -> None:
        self._agents = agents
        self._pending = sorted(
            [(d.start, "kill", d.robot) for d in scenario.dropouts]
            + [(d.end, "start", d.robot) for d in scenario.dropouts if d.end is not None]
        )

    def at(self, stamp: float) -> None:
        """Apply every kill and start due by sim time ``stamp``."""
        while self._pending and self._pending[0][0] <= stamp:
            when, what, robot = self._pending.pop(0)
            child = self._agents[robot]
            if what == "kill":
                child.restart_at = float("inf")  # its exit is no failure: no restart, no warning
                child.signal(signal.SIGKILL)
                log.info(f"dropout: killed {child.name} at {stamp:.2f} s (due {when:g} s)")
            else:
                if child.proc is not None:
                    child.proc.wait(5.0)
                child.restart_at = None
                child.start()
                log.info(f"dropout over: started {child.name} at {stamp:.2f} s (due {when:g} s)")


def _arm(session: zenoh.Session, fleet_name: str, robots: list[str], stop: StopFlag) -> list[str]:
    """Arm every robot: one release for all (``fleet go``'s message, ``why = "fleet up"``), put
    again until the guard of each of ``robots`` says it applied it, for at most
    ``_ARM_TIMEOUT`` s or until stopped; the robots whose guard did not."""
    estop = make_estop(False, (), ARM_WHY)
    deadline = time.monotonic() + _ARM_TIMEOUT
    while True:
        outcome = send(session, fleet_name, estop, timeout=1.0)
        confirmed = set(outcome.confirmed())
        missing = [r for r in robots if r not in confirmed]
        if not missing or stop.is_set() or time.monotonic() >= deadline:
            return missing


def _start_slots(scenario: Scenario) -> tuple[int, ...] | None:
    """The agents' slots as the sim's first frame gives them (its start poses), for the
    progress line; report.json takes them from the first frame that was measured."""
    t0 = float(frame_times(scenario)[0])
    targets = TargetPaths.of(scenario).at(t0).tolist()
    return first_frame_slots(scenario.control.order, robot_poses(scenario).tolist(), targets)


def _show(
    progress: Progress, scenario: Scenario, flow: FlowLog, meter: FrameMeter, ids: list[str]
) -> None:
    """The progress line: sim time, frames, and e_A / e_g of the newest frame."""
    frame = flow.newest_frame()
    if frame is None:
        return
    robots, targets = frame_arrays(frame, ids)
    quality = ""
    if not np.isnan(robots).any() and len(targets):
        m = meter(robots, targets)
        quality = f", e_A {m.e_A:.4f} rad, e_g {float(m.g_error.mean()):.4f} m"
    progress.update(
        f"{scenario.name}: t = {frame.stamp:.1f}/{scenario.duration:g} s, "
        f"frame {frame.seq + 1}{quality}"
    )


def _robot_process_exited(child: Child, code: int, restart: str) -> None:
    """An agent or guard (not essential) has exited: say so, then, with ``restart`` =
    ``on-failure`` and an exit status other than OK, start it again after the back-off."""
    now = time.monotonic()
    if child.restart_at is None:
        log.warning(f"{child.name} exited with status {code}; the others carry on")
        if restart == "on-failure" and code != exits.OK:
            delay = _BACKOFF[min(child.restarts, len(_BACKOFF) - 1)]
            child.restart_at = now + delay
            log.info(f"restarting {child.name} in {delay:g} s")
        else:
            child.restart_at = float("inf")
    elif now >= child.restart_at:
        child.restarts += 1
        child.restart_at = None
        child.start()
        if child.name.startswith("guard "):
            log.warning(f"restarted {child.name}: it is disarmed until fleet go")

"""``fleet bench transport``: the fleet's latency and scale, against bare zenoh-python.

In one run: (1) a ping-pong between this process and an echo process, peers that joined
through a router like the fleet's processes, with a frame-sized payload at the frame rate: the
transport's own round trip, the same two links as frame -> agent -> command; (2) ``fleet up``
with 7 agents at 50 Hz and (3) with 20 agents at 50 Hz, whose report gives frame-to-command
latency and frames missed.

The details are in docs/runtime.md, "`lab/bench/transport.py`".
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Literal, NamedTuple

import msgspec
import numpy as np
import zenoh

from fleet.node.realtime import flags
from fleet.node.zsession import child_args, matching, secure_files, zenoh_config
from fleet.security import keydir, names
from fleet.security.names import tls_endpoint
from fleet.wire import keys
from fleet.wire.messages import Body, Command, Frame, encode
from lab.bench.children import open_when_up
from lab.bench.pingpong import echo_keys
from lab.live import up

# Under pytest-xdist each worker (PYTEST_XDIST_WORKER=gwN) draws its ports from a block of its
# own below the kernel's ephemeral range (32768 and up on Linux): the kernel's choice of a free
# port (bind to port 0, then close) races between workers, and with any outgoing connection,
# which may take it as its own ephemeral port before the router binds it.
_WORKER_PORTS = range(20000, 32000)
_BLOCK = 1000
_drawing = threading.Lock()
_last: int | None = None  # the port this process drew last from its worker's block


def _worker_block(worker: str) -> range | None:
    """The ports of xdist worker ``worker`` (``gw0``, ``gw1``, ...); None outside xdist."""
    if not (worker.startswith("gw") and worker[2:].isdigit()):
        return None
    blocks = len(_WORKER_PORTS) // _BLOCK
    start = _WORKER_PORTS.start + (int(worker[2:]) % blocks) * _BLOCK
    return range(start, start + _BLOCK)


def _bindable(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
        return True


def free_port() -> int:
    """A loopback TCP port that nothing holds now, for a router (or a fake server) to listen on.

    Outside pytest-xdist, the kernel's choice. Under it, the next port of this worker's block
    that binds, in turn from a start set by this process's id (a bench that a test starts is a
    process of the same worker: it starts elsewhere in the block), so that a process draws no
    port twice until its block wraps."""
    global _last
    block = _worker_block(os.environ.get("PYTEST_XDIST_WORKER", ""))
    if block is None:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return int(s.getsockname()[1])
    with _drawing:
        first = (os.getpid() * 7919) if _last is None else (_last - block.start + 1)
        for k in range(len(block)):
            port = block[(first + k) % len(block)]
            if _bindable(port):
                _last = port
                return port
    raise RuntimeError(f"no free port in {block.start}-{block.stop - 1} (xdist worker block)")


def _frame_payload(bodies: int) -> bytes:
    return encode(
        Frame(
            seq=1,
            stamp=1.0,
            sent=time.time(),
            bodies=[Body(id=f"b{k}", kind="robot", x=1.0, y=2.0, yaw=0.3) for k in range(bodies)],
        )
    )


Link = Literal["peers", "clients", "tls"]
LINKS: tuple[Link, ...] = ("peers", "clients", "tls")
SECURE_ROBOT = "r1"  # whose agent the secure ping-pong's echo joins as
TARGET_SECURE_P50 = 1.3  # issue 13: fleet up p50 with TLS + ACL within 1.3x the plain run


def wait_listening(port: int, timeout: float) -> None:
    """Wait until something accepts TCP connections on loopback ``port`` (the router)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            if time.monotonic() > deadline:
                message = f"the router did not listen on port {port} in {timeout} s"
                raise RuntimeError(message) from None
            time.sleep(0.05)


class _Path(NamedTuple):
    """How one ping-pong is wired: the router's and the echo's flags, the pinger's session
    configs (``pong`` None: one session both pings and hears the pongs) and the two keys."""

    router: list[str]
    echo: list[str]
    ping: zenoh.Config
    pong: zenoh.Config | None
    ping_key: str
    pong_key: str


def _path(link: Link, port: int, name: str, robot: str | None, workdir: Path) -> _Path:
    """``peers``: as the plain fleet, peers that joined through a router and then talk
    directly (one link each way); ``clients``: plain clients of the router (two links each
    way, as under access control); ``tls``: clients over mutual TLS under the router's access
    control, from a fresh ``fleet keys init`` of a 3-robot fleet in ``workdir``: the echo is
    ``robot``'s agent (it hears frames and puts its commands), the pinger puts frames as the
    bridge and hears the commands as the recorder. ``tls`` needs ``robot``."""
    ping_key_, pong_key_ = echo_keys(name, robot)
    endpoint = f"tcp/127.0.0.1:{port}"
    robot_args = ["--robot", robot] if robot is not None else []
    if link == "peers":
        config = zenoh_config(
            mode="peer", connect=[endpoint], listen=["tcp/127.0.0.1:0"], multicast_scouting=False
        )
        return _Path(
            ["--listen", endpoint],
            [*child_args(endpoint, name), *robot_args],
            config,
            None,
            ping_key_,
            pong_key_,
        )
    if link == "clients":
        flags = ["--mode", "client", "--connect", endpoint, "--no-multicast-scouting"]

        def client() -> zenoh.Config:
            return zenoh_config(mode="client", connect=[endpoint], multicast_scouting=False)

        return _Path(
            ["--listen", endpoint],
            [*flags, "--fleet", name, *robot_args],
            client(),
            client(),
            ping_key_,
            pong_key_,
        )
    if robot is None:
        raise ValueError("the tls ping-pong echoes as a robot's agent: give robot")
    secure = tls_endpoint(endpoint)
    team = workdir / "pingpong-team.toml"
    text = team_scenario(3, 10.0)  # a fleet has at least 3 robots: r1, r2, r3
    team.write_text(text if robot in ("r1", "r2", "r3") else text.replace('"r1"', f'"{robot}"'))
    folder = workdir / "pingpong-keys"
    keydir.init(folder, team, fleet=name, listen=secure, force=True)
    return _Path(
        ["--tls", str(folder), "--listen", secure],
        ["--tls", str(folder), "--connect", secure, "--fleet", name, *robot_args],
        zenoh_config(connect=[secure], tls=secure_files(folder, names.BRIDGE)),
        zenoh_config(connect=[secure], tls=secure_files(folder, names.RECORDER)),
        ping_key_,
        pong_key_,
    )


def bench_pingpong(
    samples: int = 1000,
    rate: float = 50.0,
    bodies: int = 12,
    *,
    link: Link = "peers",
    robot: str | None = None,
) -> dict[str, float]:
    """Round trips of a frame-sized payload through a router to an echo process and back,
    over ``link`` (:func:`_path`); on the bench's own keys, or with ``robot`` on the fleet's
    frame and that robot's command."""
    port = free_port()
    name = f"bench{os.getpid()}"
    payload = _frame_payload(bodies)
    with tempfile.TemporaryDirectory(prefix="fleet-bench-pingpong-") as tmp:
        path = _path(link, port, name, robot, Path(tmp))
        router = subprocess.Popen(
            [sys.executable, "-m", "fleet", "router", *path.router, "--no-multicast-scouting"],
            start_new_session=True,
            stderr=subprocess.DEVNULL,
        )
        echo: subprocess.Popen[bytes] | None = None
        try:
            time.sleep(0.5)
            wait_listening(port, 15.0)
            echo = subprocess.Popen(
                [sys.executable, "-m", "lab.bench.pingpong", *path.echo],
                start_new_session=True,
            )
            rtts = _ping(path, payload, samples, rate)
        finally:
            for proc in (echo, router):
                if proc is not None and proc.poll() is None:
                    os.killpg(proc.pid, signal.SIGINT)
                    proc.wait(5.0)
    rtts = rtts[20:]  # warm-up
    return {
        "samples": len(rtts),
        "payload_bytes": len(payload),
        "rtt_ms_p50": round(float(np.percentile(rtts, 50)) * 1e3, 3),
        "rtt_ms_p99": round(float(np.percentile(rtts, 99)) * 1e3, 3),
    }


def _subscribed(pub: zenoh.Publisher, who: str, seconds: float) -> None:
    """Wait for ``who`` to subscribe to ``pub`` (RuntimeError after ``seconds``), then 0.5 s
    more, for its other declarations to arrive too."""
    deadline = time.monotonic() + seconds
    while not matching(pub):
        if time.monotonic() > deadline:
            raise RuntimeError(f"{who} did not subscribe in {seconds:g} s")
        time.sleep(0.05)
    time.sleep(0.5)


def _ping(path: _Path, payload: bytes, samples: int, rate: float) -> list[float]:
    """Put ``samples`` + 20 pings at ``rate``, each after the last one's pong or a 1 s wait;
    the round trips (s) of those answered."""
    got = threading.Event()
    rtts: list[float] = []
    with contextlib.ExitStack() as stack:
        session = stack.enter_context(open_when_up(path.ping))
        listener = (
            stack.enter_context(open_when_up(path.pong)) if path.pong is not None else session
        )
        pub = stack.enter_context(session.declare_publisher(path.ping_key))
        stack.enter_context(listener.declare_subscriber(path.pong_key, lambda _s: got.set()))
        _subscribed(pub, "the echo process", 30.0)
        period = 1.0 / rate
        for _ in range(samples + 20):
            got.clear()
            t0 = time.perf_counter()
            pub.put(payload)
            if got.wait(1.0):
                rtts.append(time.perf_counter() - t0)
            time.sleep(max(period - (time.perf_counter() - t0), 0.0))
    return rtts


def team_scenario(n_robots: int, duration: float, rate: float = 50.0) -> str:
    """A scenario text with ``n_robots`` robots around a walking group of 5 targets."""
    lines = [
        f'name = "bench-{n_robots}"',
        f"duration = {duration}",
        f"rate = {rate}",
        "[control]",
        'method = "hull"',  # the benches' figures in the docs are of the paper's law
        "d = 1.5",
    ]
    radius = max(3.2, 0.5 * n_robots / math.pi)
    for k in range(n_robots):
        a = 2 * math.pi * k / n_robots + 0.1
        x, y = radius * math.cos(a), radius * math.sin(a)
        lines += ["[[robots]]", f'id = "r{k + 1}"', f"pose = [{x:.3f}, {y:.3f}, {a:.3f}]"]
    group = [(-0.7, -0.3), (0.2, -0.8), (0.9, -0.1), (0.5, 0.8), (-0.5, 0.6)]
    for k, (tx, ty) in enumerate(group):
        end = tx + 0.04 * duration
        lines += [
            "[[targets]]",
            f'id = "t{k + 1}"',
            f"path = [[0.0, {tx}, {ty}], [{duration}, {end}, {ty}]]",
        ]
    return "\n".join(lines) + "\n"


def bench_fleet(
    n_robots: int,
    duration: float,
    workdir: Path,
    *,
    secure: bool = False,
    rate: float = 50.0,
    per_process: int = 1,
    guards_per_process: int | None = None,
    free_running: bool = False,
    realtime: int | None = None,
) -> dict[str, object]:
    """``fleet up`` of :func:`team_scenario` at 1x, plain or (``secure``) over mutual TLS under
    the access control, with fresh keys, its agents and guards ``per_process`` to a process;
    its report's latency, frames and settled e_g, and the sim's speed reached (its last line:
    with ``fleet up``'s wait for commands, a sim whose agents are late slows down, so few
    frames are missed but fewer frames come; ``free_running``: the sim does not wait, frames
    come at the rate, and a late agent misses them)."""
    name = f"{n_robots}x{rate:g}k{per_process}"
    path = workdir / f"bench-{name}.toml"
    path.write_text(team_scenario(n_robots, duration, rate))
    tag = "s" if secure else ""
    out = workdir / f"up-{name}{'-secure' if secure else ''}"
    with _stderr_copy() as said:
        status = up.main(
            str(path),
            speed=1.0,
            out=out,
            listen=f"tcp/127.0.0.1:{free_port()}",
            fleet_name=f"bench{name.replace('.', '_')}x{os.getpid()}{tag}",
            secure=secure,
            per_process=per_process,
            guards_per_process=guards_per_process,
            command_wait=0.0 if free_running else up.COMMAND_WAIT,
            realtime=realtime,
        )
    reached = re.findall(r"ran at x([0-9.]+) real time", said())
    speed = float(reached[-1]) if reached else None
    if not (out / "report.json").exists():  # it did not start (e.g. 100 processes on 2 cores)
        return {
            "sim_waits_for_commands": not free_running,
            "agents": n_robots,
            "rate_hz": rate,
            "per_process": per_process,
            "status": status,
            "error": "fleet up wrote no report: see its log lines above",
            "frames": 0,
            "latency_ms_p50": None,
            "latency_ms_p99": None,
            "frames_missed_max_percent": 100.0,
            "realtime": realtime,
        }
    report = json.loads((out / "report.json").read_text())
    steps = round(duration * rate)
    missed = report["frames_missed"]
    row: dict[str, object] = {
        "agents": n_robots,
        "rate_hz": rate,
        "per_process": per_process,
        "guards_per_process": per_process if guards_per_process is None else guards_per_process,
        "sim_waits_for_commands": not free_running,
        "sim_speed_reached": speed,
        "status": status,
        "frames": report["frames_received"],
        "latency_ms_p50": round(report["latency_ms_p50"], 3),
        "latency_ms_p99": round(report["latency_ms_p99"], 3),
        "frames_missed_max_percent": round(100.0 * max(missed.values()) / steps, 2),
        "frames_missed_total": sum(missed.values()),
        "e_g_settled": report["e_g_settled"],
        "realtime": realtime,
    }
    if secure:
        row["secure"] = report["secure"]  # what the run's report says it was
    return row


@contextlib.contextmanager
def _stderr_copy() -> Iterator[Callable[[], str]]:
    """While in the block, what is written to file descriptor 2 (this process's log and its
    children's, which inherit it) goes to a temporary file; after it, that text is written to
    the real stderr and the function yielded returns it."""
    text: list[str] = []
    with tempfile.TemporaryFile() as log:
        sys.stderr.flush()
        saved = os.dup(2)
        os.dup2(log.fileno(), 2)
        try:
            yield lambda: "".join(text)
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            log.seek(0)
            text.append(log.read().decode(errors="replace"))
            sys.stderr.write(text[-1])


def _ratio(a: object, b: object) -> float | None:
    if a is None or b is None:
        return None  # a run that did not start
    return round(float(a) / float(b), 2)  # type: ignore[arg-type]


def bench_transport(
    duration: float = 20.0,
    teams: tuple[int, ...] = (7, 20),
    *,
    secure: bool = False,
    samples: int = 1000,
    cases: Sequence[Case] | None = None,
    realtime: int | None = None,
) -> dict[str, object]:
    """The ping-pong and the ``fleet up`` runs (module docstring); with ``secure``, each also
    with TLS + access control, side by side in the same run (:func:`_with_secure`); with
    ``cases``, those cases instead of the ``teams`` (:func:`bench_cases`), their agents at
    SCHED_FIFO ``realtime`` when given."""
    if cases is not None:
        return bench_cases(cases, duration, realtime)
    if secure:
        return _with_secure(duration, teams, samples)
    bare = bench_pingpong(samples)
    with tempfile.TemporaryDirectory() as tmp:
        runs = [bench_fleet(n, duration, Path(tmp)) for n in teams]
    _versus_bare(runs, bare)
    return {"bare_zenoh_pingpong": bare, "fleet": runs, "cases": [_case_row(r, bare) for r in runs]}


class Case(NamedTuple):
    """One case of the scaling matrix: ``agents`` at ``rate`` Hz, ``per_process`` to a process
    (agents = 1: one robot-agent answering frames, against the ping-pong; see
    :func:`bench_single_agent`)."""

    agents: int
    rate: float
    per_process: int


MATRIX_TEAMS = (7, 20, 50)
MATRIX_RATES = (50.0, 100.0)


def hosted_k(agents: int) -> int:
    """The hosting K of the matrix: two processes of agents (and two of guards), one per core
    of this 2-core machine (a single host does every agent's step on one core, and 50 steps
    take longer than a 100 Hz frame period there)."""
    return max(1, math.ceil(agents / 2))


def parse_cases(text: str) -> list[Case]:
    """``all`` (1 agent, then 7, 20 and 50 at 50 and 100 Hz, each with K = 1 and hosted), or a
    comma-separated list of ``NxR`` (both K) and ``NxRkK`` (that K), e.g. ``7x50,50x100k25``.
    ValueError naming the bad item."""
    if text.strip() == "all":
        items = ["1x50"] + [f"{n}x{r:g}" for r in MATRIX_RATES for n in MATRIX_TEAMS]
    else:
        items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise ValueError("--cases: no case given (e.g. 7x50,50x100 or all)")
    cases: list[Case] = []
    for item in items:
        try:
            team, _, rest = item.partition("x")
            rate_text, _, k_text = rest.partition("k")
            n, rate = int(team), float(rate_text)
            # Hosted first: a K = 1 case of many robots loads the machine for a while after it.
            ks = [int(k_text)] if k_text else ([1] if n == 1 else [hosted_k(n), 1])
        except ValueError:
            raise ValueError(
                f"--cases: {item!r} is not NxR or NxRkK (e.g. 7x50, 50x100k25)"
            ) from None
        if (
            not (n == 1 or n >= 3)
            or not (0.0 < rate <= 400.0)
            or any(not 1 <= k <= max(n, 1) for k in ks)
        ):
            raise ValueError(f"--cases: {item!r}: N must be 1 or >= 3, 0 < R <= 400, 1 <= K <= N")
        cases += [Case(n, rate, k) for k in ks]
    return cases


def _case_row(run: dict[str, object], bare: dict[str, float]) -> dict[str, object]:
    return {
        "agents": run["agents"],
        "rate": run["rate_hz"],
        "per_process": run["per_process"],
        "latency_ms_p50": run["latency_ms_p50"],
        "latency_ms_p99": run["latency_ms_p99"],
        "missed_pct": run["frames_missed_max_percent"],
        "pingpong_ms_p50": bare["rtt_ms_p50"],
        "sim_speed_reached": run.get("sim_speed_reached"),
        "sim_waits_for_commands": run.get("sim_waits_for_commands"),
        "realtime": run.get("realtime"),
    } | ({"error": run["error"]} if "error" in run else {})


def bench_cases(
    cases: Sequence[Case], duration: float, realtime: int | None = None
) -> dict[str, object]:
    """Each case right after a ping-pong of its own at its rate (the machine's load changes
    during a long run; each case is set beside the round trip measured just before it):
    ``cases`` rows as the issue asks, the ``fleet`` rows of the ``fleet up`` runs in full, and
    ``bare_zenoh_pingpong`` the first ping-pong. The load average before and after."""
    load_before = os.getloadavg()[0]
    rows: list[dict[str, object]] = []
    runs: list[dict[str, object]] = []
    pings: list[dict[str, float]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for case in cases:
            settled = _settle()
            samples = max(100, round(5.0 * case.rate))  # 5 s of round trips
            bare = bench_pingpong(samples, case.rate)
            pings.append(bare)
            if case.agents == 1:
                one = bench_single_agent(samples, case.rate, Path(tmp), realtime)
                rows.append(
                    {
                        "agents": 1,
                        "rate": case.rate,
                        "per_process": 1,
                        "latency_ms_p50": one["rtt_ms_p50"],
                        "latency_ms_p99": one["rtt_ms_p99"],
                        "missed_pct": one["missed_pct"],
                        "pingpong_ms_p50": bare["rtt_ms_p50"],
                        "pingpong_ms_p99": bare["rtt_ms_p99"],
                        "target_p50_within_pingpong_plus_0.3_ms": one["rtt_ms_p50"]
                        <= bare["rtt_ms_p50"] + 0.3,
                        "load_average_1m": round(os.getloadavg()[0], 2),
                        "idle_wait_s": settled,
                        "realtime": realtime,
                    }
                )
                continue
            run = bench_fleet(
                case.agents,
                duration,
                Path(tmp),
                rate=case.rate,
                per_process=case.per_process,
                free_running=True,
                realtime=realtime,
            )
            _versus_bare([run], bare)
            runs.append(run)
            rows.append(
                _case_row(run, bare)
                | {"load_average_1m": round(os.getloadavg()[0], 2), "idle_wait_s": settled}
            )
    return {
        "bare_zenoh_pingpong": pings[0],
        "fleet": runs,
        "cases": rows,
        "hosted_k": "ceil(agents / 2): two agent processes and two guard processes",
        "load_average_1m": [round(load_before, 2), round(os.getloadavg()[0], 2)],
    }


def _settle(busy: float = 50.0, longest: float = 90.0) -> float:
    """Wait until the machine's CPUs were less than ``busy`` % busy over a second (at most
    ``longest`` s): what the last case left running (100 processes ending, a recorder writing
    its file) must not count in the next one. The seconds waited."""
    import psutil  # type: ignore[import-untyped]  # pulled in by rerun-sdk; no stubs installed

    start = time.monotonic()
    while psutil.cpu_percent(interval=1.0) >= busy and time.monotonic() - start < longest:
        pass
    return round(time.monotonic() - start, 1)


def bench_single_agent(
    samples: int, rate: float, workdir: Path, realtime: int | None = None
) -> dict[str, float]:
    """One robot-agent (r1 of a 3-robot team) as the ping-pong's echo: this process puts a frame
    on ``mocap/frame`` and waits for r1's command for it on ``robots/r1/cmd``, peers joined
    through a router as in the ping-pong (and as ``fleet up`` joins them), at ``rate``; the
    frame -> command round trips (ms), and the share of frames not answered within 1 s."""
    port = free_port()
    name = f"bench1a{os.getpid()}"
    endpoint = f"tcp/127.0.0.1:{port}"
    team = workdir / "single-agent.toml"
    team.write_text(team_scenario(3, 60.0, rate))
    router = subprocess.Popen(
        [sys.executable, "-m", "fleet", "router", "--listen", endpoint, "--no-multicast-scouting"],
        start_new_session=True,
        stderr=subprocess.DEVNULL,
    )
    agent: subprocess.Popen[bytes] | None = None
    rtts: list[float] = []
    sent = 0
    try:
        wait_listening(port, 15.0)
        agent = subprocess.Popen(
            [sys.executable, "-m", "robot_agent", str(team), "--robot", "r1",
             *child_args(endpoint, name), *flags(realtime)],
            start_new_session=True,
            stderr=subprocess.DEVNULL,
        )  # fmt: skip
        config = zenoh_config(
            mode="peer", connect=[endpoint], listen=["tcp/127.0.0.1:0"], multicast_scouting=False
        )
        answered: dict[int, float] = {}
        lock = threading.Lock()
        got = threading.Event()
        decoder = msgspec.msgpack.Decoder(Command)

        def on_cmd(sample: zenoh.Sample) -> None:
            seq = decoder.decode(sample.payload.to_bytes()).frame_seq
            with lock:
                answered[seq] = time.perf_counter()
            got.set()

        bodies = single_agent_bodies(team)
        with (
            open_when_up(config) as session,
            session.declare_publisher(keys.frame(name)) as pub,
            session.declare_subscriber(keys.cmd(name, "r1"), on_cmd),
        ):
            _subscribed(pub, "the agent", 60.0)
            period = 1.0 / rate
            for seq in range(samples + 20):
                payload = encode(
                    Frame(seq=seq, stamp=seq * period, sent=time.time(), bodies=bodies)
                )
                got.clear()
                t0 = time.perf_counter()
                pub.put(payload)
                sent += 1
                while True:
                    with lock:
                        t1 = answered.get(seq)
                    if t1 is not None or not got.wait(max(t0 + 1.0 - time.perf_counter(), 0.0)):
                        break
                    got.clear()
                if t1 is not None and seq >= 20:
                    rtts.append(t1 - t0)
                time.sleep(max(period - (time.perf_counter() - t0), 0.0))
    finally:
        _interrupt(agent, router)
    return _round_trips(rtts, sent)


def _interrupt(*procs: subprocess.Popen[bytes] | None) -> None:
    """SIGINT to each of ``procs`` still running, then wait for it (5 s at most)."""
    for proc in procs:
        if proc is not None and proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            proc.wait(5.0)


def _round_trips(rtts: list[float], sent: int) -> dict[str, float]:
    """:func:`bench_single_agent`'s figures from its round trips (s) of ``sent`` frames, the
    first 20 of which were warm-up."""
    if not rtts:
        raise RuntimeError("the agent answered no frame")
    return {
        "samples": len(rtts),
        "rtt_ms_p50": round(float(np.percentile(rtts, 50)) * 1e3, 3),
        "rtt_ms_p99": round(float(np.percentile(rtts, 99)) * 1e3, 3),
        "missed_pct": round(100.0 * (1.0 - len(rtts) / max(sent - 20, 1)), 2),
    }


def single_agent_bodies(team: Path) -> list[Body]:
    """The bodies of :func:`team_scenario`'s start: its robots and targets where they begin."""
    from fleet.config.loader import load_scenario

    scenario = load_scenario(team)
    bodies = [
        Body(id=r.id, kind="robot", x=r.pose[0], y=r.pose[1], yaw=r.pose[2])
        for r in scenario.robots
    ]
    for t in scenario.targets:
        x, y = t.path[0][1], t.path[0][2]
        bodies.append(Body(id=t.id, kind="target", x=x, y=y))
    return bodies


def _versus_bare(runs: list[dict[str, object]], bare: dict[str, float]) -> None:
    for run in runs:
        run["p50_vs_bare_rtt"] = _ratio(run["latency_ms_p50"], bare["rtt_ms_p50"])
        run["p99_vs_bare_rtt"] = _ratio(run["latency_ms_p99"], bare["rtt_ms_p99"])


def _with_secure(duration: float, teams: tuple[int, ...], samples: int) -> dict[str, object]:
    """The plain figures as without ``--secure`` (the ping-pong on the fleet's keys instead of
    the bench's), and beside them a ``secure`` section: the ping-pong as plain clients of the
    router and as TLS + ACL clients, and each ``fleet up`` again secured, right after its plain
    run, with the ratios secure / plain and the 1.3x target."""
    load_before = os.getloadavg()[0]
    pings = {link: bench_pingpong(samples, link=link, robot=SECURE_ROBOT) for link in LINKS}
    plain: list[dict[str, object]] = []
    secured: list[dict[str, object]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in teams:
            plain.append(bench_fleet(n, duration, Path(tmp)))
            secured.append(bench_fleet(n, duration, Path(tmp), secure=True))
    bare = pings["peers"]
    _versus_bare(plain, bare)
    for run, base in zip(secured, plain, strict=True):
        run["p50_secure_vs_plain"] = _ratio(run["latency_ms_p50"], base["latency_ms_p50"])
        run["p99_secure_vs_plain"] = _ratio(run["latency_ms_p99"], base["latency_ms_p99"])
        run["target_1.3x_met"] = float(run["p50_secure_vs_plain"]) <= TARGET_SECURE_P50  # type: ignore[arg-type]
    clients, tls = pings["clients"], pings["tls"]
    return {
        "bare_zenoh_pingpong": bare,
        "fleet": plain,
        "secure": {
            "pingpong_keys": list(echo_keys(f"bench{os.getpid()}", SECURE_ROBOT)),
            "pingpong_plain_clients": clients,
            "pingpong_tls_acl_clients": tls,
            "pingpong_p50_clients_vs_peers": _ratio(clients["rtt_ms_p50"], bare["rtt_ms_p50"]),
            "pingpong_p50_tls_vs_clients": _ratio(tls["rtt_ms_p50"], clients["rtt_ms_p50"]),
            "pingpong_p50_tls_vs_peers": _ratio(tls["rtt_ms_p50"], bare["rtt_ms_p50"]),
            "pingpong_p99_tls_vs_clients": _ratio(tls["rtt_ms_p99"], clients["rtt_ms_p99"]),
            "fleet": secured,
            "target": f"fleet up p50 with TLS + ACL <= {TARGET_SECURE_P50}x the plain run",
            "target_1.3x_met": all(bool(run["target_1.3x_met"]) for run in secured),
            "load_average_1m": [round(load_before, 2), round(os.getloadavg()[0], 2)],
        },
    }

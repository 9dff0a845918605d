"""``fleet up`` when one of its processes dies: exit 1 naming the router, bridge or recorder
(the sim's crash is in test_up.py); ``--restart on-failure``'s back-off, in order and counted;
a dead guard: its robot leaves the active set, and a restarted guard is disarmed until
``fleet go``.

Each test starts ``fleet up`` on loopback on a port of its own, finds its children by process
id among the descendants of that ``fleet up`` (by their command lines) and kills only those.
Every wait is on a condition, with a bound for hanging; nothing here is timed, but for the
router that cannot listen, which must end ``fleet up`` well inside the 60 s start wait it used
to sit out.
"""

from __future__ import annotations

import json
import re
import signal
import socket
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import msgspec
import psutil  # type: ignore[import-untyped]  # pulled in by rerun-sdk; no stubs installed
import pytest
import zenoh

from fleet.node.zsession import zenoh_config
from fleet.wire import keys
from fleet.wire.messages import Command, Frame
from tests.live.procs import (
    ROOT,
    Process,
    Processes,
    ended,
    free_port,
    unique_fleet,
    wait_for,
)

SCENARIO = ROOT / "deploy" / "scenarios" / "paper-test1.toml"
ROBOTS = [f"r{k}" for k in range(1, 6)]
CHILDREN = 14  # router, recorder, bridge, 5 agents, 5 guards, sim
BOUND = 60.0  # s, for anything to happen before a test gives up


def _scenario(tmp_path: Path, duration: float) -> Path:
    path = tmp_path / "long.toml"
    path.write_text(SCENARIO.read_text().replace("duration = 60.0", f"duration = {duration}"))
    return path


def _up(procs: Processes, tmp_path: Path, fleet: str, *extra: str) -> tuple[Process, str]:
    """``fleet up`` on a long paper-test1 (it never ends by itself here), once its run has
    started (the sim too); it and its router's endpoint."""
    listen = f"tcp/127.0.0.1:{free_port()}"
    up = procs.start(
        "-m",
        "fleet",
        "up",
        str(_scenario(tmp_path, 600.0)),
        "--out",
        str(tmp_path / "out"),
        "--listen",
        listen,
        "--fleet",
        fleet,
        *extra,
    )
    wait_for(lambda: "agents, 600 s of sim time" in up.output(), BOUND, "the run to start")
    wait_for(lambda: len(up.tree()) == CHILDREN, BOUND, f"its {CHILDREN} children")
    return up, listen


def _is(p: psutil.Process, *words: str) -> bool:
    """Whether ``p`` runs ``python -m WORDS...`` (e.g. ``fleet router``, ``robot_agent``)."""
    try:
        argv = p.cmdline()
    except psutil.Error:  # ended meanwhile
        return False
    return bool(argv[1 : 2 + len(words)] == ["-m", *words])


def _one(up: Process, *words: str, robot: str | None = None) -> psutil.Process:
    """The one running child of ``up`` that runs ``python -m WORDS`` (for ``robot``)."""
    flag = [] if robot is None else ["--robot", robot]
    found = [p for p in up.tree() if _is(p, *words) and _has(p, flag)]
    assert len(found) == 1, [p.cmdline() for p in found]
    return found[0]


def _has(p: psutil.Process, args: list[str]) -> bool:
    """Whether ``args`` appear, in a row, in ``p``'s command line."""
    try:
        argv = p.cmdline()
    except psutil.Error:
        return False
    return any(argv[k : k + len(args)] == args for k in range(len(argv)))


@pytest.mark.parametrize(
    ("name", "words"),
    [
        ("router", ("fleet", "router")),
        ("bridge", ("mocap_bridge",)),
        ("recorder", ("fleet", "record")),
    ],
)
def test_a_dead_router_bridge_or_recorder_ends_the_run_with_exit_1_naming_it(
    procs: Processes, tmp_path: Path, name: str, words: tuple[str, ...]
) -> None:
    fleet = unique_fleet(f"dies-{name}")
    up, endpoint = _up(procs, tmp_path, fleet)
    with _watching(endpoint, fleet):
        pass  # the frames flow
    tree = up.tree()
    _one(up, *words).kill()
    assert up.proc.wait(BOUND) == 1, up.output()
    assert f"{name} exited with status -9: stopping everything" in up.output()
    # and it stopped everything else itself (the test's cleanup has not run yet)
    wait_for(lambda: all(ended(p) for p in tree), BOUND, "every process of the run to end")
    # how it ended: first on the last line, before any figure, and in report.json
    why = f"failed: {name} exited with status -9"
    last = up.output().strip().splitlines()[-1]
    assert last.startswith(f"[fleet up] {why} (exit 1) after "), last
    assert last.index("e_g settled") > len(why)
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert (report["ended"], report["exit_code"]) == (why, 1)
    ran = (report["frames_received"] + report["frames_lost"]) / report["rate"]
    assert report["duration"] == pytest.approx(ran)
    assert 0 < report["duration"] < 600.0  # what ran, not the scenario's 600 s


def test_a_router_that_cannot_listen_ends_fleet_up_at_once_in_one_line(
    procs: Processes, tmp_path: Path
) -> None:
    """Its port taken: ``fleet up`` starts nothing (no recorder, no keys, no out folder) and
    exits 1 with one line naming the endpoint and the cause. (It used to start everything and
    fail after the 60 s start wait with "the bridge did not subscribe to the sim's truth".)"""
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        endpoint = f"tcp/127.0.0.1:{taken.getsockname()[1]}"
        began = time.monotonic()
        up = procs.start(
            "-m", "fleet", "up", str(SCENARIO), "--out", str(tmp_path / "out"),
            "--listen", endpoint, "--fleet", unique_fleet("taken"),
        )  # fmt: skip
        assert up.proc.wait(BOUND) == 1, up.output()
        took = time.monotonic() - began
    lines = up.output().strip().splitlines()
    assert lines == [f"[fleet up] the router cannot listen on {endpoint}: Address already in use"]
    assert not (tmp_path / "out").exists()
    assert took < BOUND / 2, f"{took:.1f} s"


class _Watch:
    """What a client of the run's router sees: each robot's token changes (True: declared) and
    the newest frame each robot's agent answered."""

    def __init__(self) -> None:
        self.tokens: dict[str, list[bool]] = {r: [] for r in ROBOTS}
        self.newest: dict[str, int] = dict.fromkeys(ROBOTS, -1)

    def answering(self, frames: int) -> bool:
        """Whether every agent has answered a frame beyond ``frames``."""
        return min(self.newest.values()) > frames


@contextmanager
def _watching(endpoint: str, fleet: str) -> Iterator[_Watch]:
    seen = _Watch()
    decoder = msgspec.msgpack.Decoder(Command)

    def on_alive(sample: zenoh.Sample) -> None:
        robot = keys.robot_of(str(sample.key_expr))
        if robot in seen.tokens:
            seen.tokens[robot].append(sample.kind == zenoh.SampleKind.PUT)

    def on_cmd(sample: zenoh.Sample) -> None:
        robot = keys.robot_of(str(sample.key_expr))
        seq = decoder.decode(sample.payload.to_bytes()).frame_seq
        if robot in seen.newest:
            seen.newest[robot] = max(seen.newest[robot], seq)

    config = zenoh_config(mode="client", connect=[endpoint], multicast_scouting=False)
    with (
        zenoh.open(config) as session,
        session.liveliness().declare_subscriber(keys.all_alive(fleet), on_alive, history=True),
        session.declare_subscriber(keys.all_cmds(fleet), on_cmd),
    ):
        wait_for(lambda: seen.answering(25), BOUND, "every agent to answer 25 frames")
        yield seen


def _restarting(output: str, robot: str) -> list[str]:
    """The back-offs ``fleet up`` announced for ``robot``'s agent, in order (``"0.5"``, ...)."""
    return re.findall(rf"restarting agent {robot} in ([\d.]+) s", output)


def test_restart_on_failure_backs_off_longer_each_time_and_counts_each_restart(
    procs: Processes, tmp_path: Path
) -> None:
    fleet = unique_fleet("backoff")
    up, endpoint = _up(procs, tmp_path, fleet, "--restart", "on-failure")
    backoffs = ["0.5", "1", "2", "5"]  # docs/runtime.md: after 0.5, 1, 2, then 5 s
    with _watching(endpoint, fleet) as seen:
        changes = seen.tokens["r2"]
        killed: set[int] = set()
        for n in range(1, len(backoffs) + 1):
            agent = _one(up, "robot_agent", robot="r2")
            assert agent.pid not in killed
            downs = changes.count(False)

            def gone(downs: int = downs) -> bool:
                return changes.count(False) > downs

            def announced(n: int = n) -> bool:
                return len(_restarting(up.output(), "r2")) == n

            agent.kill()
            killed.add(agent.pid)
            wait_for(gone, BOUND, "r2's token to go")
            wait_for(announced, BOUND, f"restart {n} to be announced")
            # restarted: a new process, whose token comes back
            wait_for(lambda: changes[-1:] == [True], BOUND, f"r2's token after restart {n}")
            assert _one(up, "robot_agent", robot="r2").pid not in killed
        answered = seen.newest["r2"]
        wait_for(lambda: seen.newest["r2"] > answered, BOUND, "r2's commands after the last")
        assert all(seen.tokens[r] == [True] for r in ROBOTS if r != "r2")  # the others went on
    up.signal(signal.SIGINT)
    assert up.proc.wait(BOUND) == 130, up.output()
    out = up.output()
    assert _restarting(out, "r2") == backoffs
    assert out.count("agent r2 exited with status -9; the others carry on") == len(backoffs)
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["agents_restarted"] == {r: (len(backoffs) if r == "r2" else 0) for r in ROBOTS}


@pytest.mark.parametrize(
    ("restart", "signum", "status"),
    [("never", signal.SIGKILL, -9), ("on-failure", signal.SIGINT, 0)],
    ids=["killed-without-restart", "clean-exit-with-on-failure"],
)
def test_an_agent_is_not_restarted_without_on_failure_or_after_a_clean_exit(
    procs: Processes, tmp_path: Path, restart: str, signum: int, status: int
) -> None:
    fleet = unique_fleet(f"norestart-{restart}")
    up, endpoint = _up(procs, tmp_path, fleet, "--restart", restart)
    with _watching(endpoint, fleet):
        _one(up, "robot_agent", robot="r2").send_signal(signum)
        said = f"agent r2 exited with status {status}; the others carry on"
        wait_for(lambda: said in up.output(), BOUND, "the exit to be reported")
    # fleet up decides on a restart where it reports the exit: the decision is made by now
    up.signal(signal.SIGINT)
    assert up.proc.wait(BOUND) == 130, up.output()
    assert _restarting(up.output(), "r2") == []
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert report["agents_restarted"]["r2"] == 0


def test_a_dead_guard_takes_its_robot_out_and_a_restarted_one_waits_for_fleet_go(
    procs: Processes, tmp_path: Path
) -> None:
    """r2's guard killed: ``fleet up`` says so and carries on, the frames leave r2 out of the
    active set; restarted (``--restart on-failure``), the guard is disarmed, so r2 stays out
    until ``fleet go --robot r2``, and then it is back."""
    fleet = unique_fleet("guard")
    up, endpoint = _up(procs, tmp_path, fleet, "--restart", "on-failure")
    active: list[list[str] | None] = []
    decoder = msgspec.msgpack.Decoder(Frame)

    def on_frame(sample: zenoh.Sample) -> None:
        active.append(decoder.decode(sample.payload.to_bytes()).active)

    def newest() -> list[str] | None:
        return active[-1] if active else None

    config = zenoh_config(mode="client", connect=[endpoint], multicast_scouting=False)
    with (
        zenoh.open(config) as session,
        session.declare_subscriber(keys.frame(fleet), on_frame),
    ):
        wait_for(lambda: newest() == ROBOTS, BOUND, "every robot active")
        _one(up, "robot_guard", robot="r2").kill()
        others = [r for r in ROBOTS if r != "r2"]
        wait_for(lambda: newest() == others, BOUND, "r2 out of the active set")
        said = "guard r2 exited with status -9; the others carry on"
        wait_for(lambda: said in up.output(), BOUND, "the guard's death reported")
        wait_for(lambda: "restarted guard r2: it is disarmed" in up.output(), BOUND, "a restart")
        seen = len(active)
        wait_for(lambda: len(active) > seen + 100, BOUND, "two seconds of frames more")
        assert all(a == others for a in active[seen:]), "r2 back without fleet go"
        go = procs.start(
            "-m", "fleet", "go", "--robot", "r2", "--connect", endpoint, "--fleet", fleet
        )
        assert go.proc.wait(BOUND) == 0, go.output()
        wait_for(lambda: newest() == ROBOTS, BOUND, "r2 back after fleet go")
    up.signal(signal.SIGINT)
    assert up.proc.wait(BOUND) == 130, up.output()

"""``--dry-run`` on every long-running command, and argument errors before any session opens.

A dry run checks what a real start checks, prints one line and exits 0 without opening a Zenoh
session (``zenoh.open`` fails the test here if it is called); a problem is exit 2. The last
tests start real processes with no router to reach: their argument errors must still be exit 2
(found before the session), not 1 (the session failing).
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest
import zenoh

from fleet.config.loader import load_scenario
from fleet.node import realtime
from fleet.security import keydir
from lab.bench.transport import free_port
from lab.cli import cli as fleet_cli
from mocap_bridge.process import cli as bridge_cli
from robot_agent.process import cli as agent_cli
from robot_guard.process import cli as guard_cli
from sim.process import cli as sim_cli

ROOT = Path(__file__).resolve().parents[1]
LAB = str(ROOT / "deploy" / "fleets" / "lab.toml")
RIG = str(ROOT / "deploy" / "rigs" / "qualisys-lab.toml")
PAIR = str(ROOT / "deploy" / "scenarios" / "pair.toml")
LAB_ROUTER = "tls/192.168.1.10:7447"

Cli = Callable[[Sequence[str] | None], int]


@pytest.fixture(autouse=True)
def no_session(monkeypatch: pytest.MonkeyPatch) -> None:
    """Any session a test here opens fails it."""

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("a dry run opened a zenoh session")

    monkeypatch.setattr(zenoh, "open", refuse)


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The lab's key directory, as ``fleet keys init`` makes it on the lab PC."""
    directory = tmp_path_factory.mktemp("keys") / "lab"
    keydir.init(directory, LAB, fleet="lab", listen=LAB_ROUTER)
    return directory


def _run(cli: Cli, argv: Sequence[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = cli(list(argv))
    out, err = capsys.readouterr()
    return code, (out + err).strip()


def test_each_program_says_what_it_would_run_in_one_line(
    keys: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    tls = ["--tls", str(keys), "--connect", LAB_ROUTER, "--fleet", "lab", "--lease", "0.5"]
    n = len(load_scenario(PAIR).robots)
    cases: list[tuple[Cli, list[str], str]] = [
        (
            guard_cli,
            [LAB, "--robot", "r1", *tls, "--ros2-connect", "tcp/127.0.0.1:7448"],
            "dry run: robot-guard r1 of team lab, fleet lab, commands at 50 Hz, client of "
            f"{LAB_ROUTER} as guard-r1, cmd_vel tb3_1/cmd_vel (TwistStamped) through "
            "tcp/127.0.0.1:7448",
        ),
        (
            agent_cli,
            [LAB, "--robot", "r3", *tls],
            "dry run: robot-agent r3 of team lab (5 robots), fleet lab, frames at 50 Hz, "
            f"client of {LAB_ROUTER} as agent-r3",
        ),
        (
            bridge_cli,
            ["--rig", RIG, "--team", LAB, *tls],
            "dry run: mocap-bridge qualisys 192.168.1.20:22223 (frames=frequency:50), 8 bodies "
            "of rig qualisys-lab at 50 Hz, active set of team lab (5 robots), fleet lab, "
            f"client of {LAB_ROUTER} as bridge",
        ),
        (
            sim_cli,
            [PAIR, "--speed", "4", "--mode", "client", "--connect", "tcp/127.0.0.1:7447"],
            "dry run: fleet-sim scenario pair: 3000 frames at 50 Hz, x4, truth on "
            "fleet/default/sim/truth, moved by fleet/default/robots/*/base, client of "
            "tcp/127.0.0.1:7447",
        ),
        (
            fleet_cli,
            ["router", "--tls", str(keys), "--no-multicast-scouting", "--lease", "0.5"],
            f"dry run: fleet router listening on {LAB_ROUTER}, no multicast scouting (mutual "
            f"TLS, access control of {keys}/router.json5)",
        ),
        (
            fleet_cli,
            ["record", "--team", LAB, "--out", "run.rrd", "--spawn", *tls],
            "dry run: fleet record fleet lab (team lab) to run.rrd and a spawned viewer, client "
            f"of {LAB_ROUTER} as recorder",
        ),
        (
            fleet_cli,
            ["up", PAIR, "--out", "out/x", "--secure", "--no-arm"],
            f"dry run: fleet up {PAIR}: router on tcp/127.0.0.1:7447 (mutual TLS, fresh keys), "
            f"sim, bridge, recorder to out/x/run.rrd, {n} agents and {n} guards (restart never, "
            "not armed), fleet default, x1",
        ),
    ]
    for cli, argv, expected in cases:
        assert _run(cli, [*argv, "--dry-run"], capsys) == (0, expected)


def test_realtime_is_in_the_line_or_refused_in_one(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(realtime, "refusal", lambda prio: None)
    n = len(load_scenario(PAIR).robots)
    assert _run(agent_cli, [LAB, "--robot", "r3", "--realtime", "20", "--dry-run"], capsys) == (
        0,
        "dry run: robot-agent r3 of team lab (5 robots), fleet lab, frames at 50 Hz, "
        "SCHED_FIFO priority 20, peer listening on tcp/[::]:0, connected to "
        "tcp/192.168.1.10:7447",
    )
    code, text = _run(guard_cli, [PAIR, "--robot", "r1", "--realtime", "30", "--dry-run"], capsys)
    assert code == 0
    assert text.startswith(
        "dry run: robot-guard r1 of team pair, fleet default, commands at 50 Hz, "
        "SCHED_FIFO priority 30, peer listening on"
    )
    assert _run(fleet_cli, ["up", PAIR, "--realtime", "20", "--dry-run"], capsys) == (
        0,
        f"dry run: fleet up {PAIR}: router on tcp/127.0.0.1:7447, sim, bridge, recorder to "
        f"out/up/run.rrd, {n} agents and {n} guards (restart never, armed, agents at SCHED_FIFO "
        "20), fleet default, x1",
    )
    monkeypatch.setattr(realtime, "refusal", lambda prio: f"rtprio limit below {prio}")
    for cli, argv in [
        (agent_cli, [LAB, "--robot", "r3"]),
        (agent_cli, [LAB, "--robot", "r3", "--robot", "r4"]),
        (guard_cli, [LAB, "--robot", "r3"]),
        (guard_cli, [LAB, "--robot", "r3", "--robot", "r4"]),
        (fleet_cli, ["up", PAIR]),
    ]:
        code, text = _run(cli, [*argv, "--realtime", "20", "--dry-run"], capsys)
        assert (code, len(text.splitlines())) == (2, 1), (argv, text)
        assert "--realtime 20: rtprio limit below 20" in text, (argv, text)
    code, text = _run(fleet_cli, ["bench", "timing", "--realtime", "20"], capsys)
    assert (code, text) == (2, "fleet bench: --realtime is for transport --cases")


def test_the_fleet_is_the_fleet_files_name_unless_fleet_says_another(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """lab.toml says ``name = "lab"``: each process given it joins fleet lab (a robot-agent
    given it ran as fleet default and handled no frame), ``--fleet`` wins, and a scenario, which
    names no fleet, runs as ``default`` as fleet up does."""
    for cli, argv in [
        (agent_cli, [LAB, "--robot", "r2"]),
        (agent_cli, [LAB, "--robot", "r2", "--robot", "r3"]),
        (guard_cli, [LAB, "--robot", "r2"]),
        (guard_cli, [LAB, "--robot", "r2", "--robot", "r3"]),
        (bridge_cli, ["--rig", RIG, "--team", LAB]),
        (fleet_cli, ["record", "--team", LAB, "--out", "run.rrd"]),
    ]:
        code, text = _run(cli, [*argv, "--dry-run"], capsys)
        assert (code, ", fleet lab, " in text or " fleet lab (" in text) == (0, True), text
        code, text = _run(cli, [*argv, "--fleet", "other", "--dry-run"], capsys)
        assert (code, "fleet other" in text, "fleet lab" in text) == (0, True, False), text
    code, text = _run(agent_cli, [PAIR, "--robot", "r1", "--dry-run"], capsys)
    assert (code, ", fleet default, " in text) == (0, True), text
    spaced = tmp_path / "spaced.toml"
    spaced.write_text(Path(LAB).read_text().replace('name = "lab"', 'name = "the lab"'))
    code, text = _run(guard_cli, [str(spaced), "--robot", "r1", "--dry-run"], capsys)
    assert (code, len(text.splitlines())) == (2, 1), text
    assert "the fleet file's name" in text, text
    assert "give --fleet NAME" in text, text
    renamed = [str(spaced), "--robot", "r1", "--fleet", "x", "--dry-run"]
    assert _run(guard_cli, renamed, capsys)[0] == 0


def test_a_dry_run_finds_what_a_start_would_refuse(
    keys: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    slow_rig = tmp_path / "rig.toml"
    slow_rig.write_text(Path(RIG).read_text().replace("rate = 50.0", "rate = 100.0"))
    cases: list[tuple[Cli, list[str], str]] = [
        (guard_cli, [LAB, "--robot", "r1", "--ros2-connect", "7448"], "expected PROTOCOL/"),
        (agent_cli, [LAB, "--robot", "r1", "--tls", str(tmp_path)], "ca.pem is missing"),
        (guard_cli, [LAB, "--robot", "r1", "--tls", str(keys), "--mode", "peer"], "not a peer"),
        (bridge_cli, ["--rig", str(slow_rig), "--team", LAB], "streams at 100 Hz but"),
        (bridge_cli, ["--source", "replay"], "--source replay needs a FILE"),
        (bridge_cli, ["--source", "replay", str(tmp_path / "no.rrd")], "no such file"),
        (bridge_cli, ["--source", "qualisys", "qtm:0", "--rig", RIG], "bad port"),
        (fleet_cli, ["router", "--listen", "nowhere"], "Endpoints must be"),
        (fleet_cli, ["record", "--team", LAB], "nowhere to record"),
        (fleet_cli, ["up", PAIR, "--connect", "tcp/10.0.0.1:7447"], "takes a rerun viewer URL"),
    ]
    for cli, argv, expected in cases:
        code, text = _run(cli, [*argv, "--dry-run"], capsys)
        assert (code, len(text.splitlines())) == (2, 1), (argv, text)
        assert expected in text, (argv, text)


def test_the_rig_rate_must_be_the_fleet_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The bridge forwards every frame: a rig faster than the fleet file is refused, and the
    line says how to make them agree."""
    rig = tmp_path / "rig.toml"
    rig.write_text(Path(RIG).read_text().replace("rate = 50.0", "rate = 100.0"))
    code, text = _run(bridge_cli, ["--rig", str(rig), "--team", LAB, "--dry-run"], capsys)
    assert code == 2
    assert text == (
        f"[mocap-bridge] {LAB}: rig 'qualisys-lab' streams at 100 Hz but the fleet file's rate "
        "is 50 Hz: the bridge forwards every frame and the agents expect 50 Hz; make them equal "
        '(for QTM: rate = 50 in the rig and options = { frames = "frequency:50" } in its '
        "[source])"
    )
    # Without --team there is no fleet rate to compare with: the rig alone is fine.
    assert _run(bridge_cli, ["--rig", str(rig), "--dry-run"], capsys)[0] == 0


@pytest.mark.live
@pytest.mark.parametrize(
    "argv",
    [
        ["-m", "mocap_bridge", "--source", "replay"],
        ["-m", "mocap_bridge", "--source", "qualisys", "qtm:99999", "--rig", RIG],
        ["-m", "mocap_bridge", "--source", "motioncapture", "no-such-system", "--rig", RIG],
        ["-m", "robot_guard", LAB, "--robot", "r1", "--ros2-connect", "localhost:7448"],
        ["-m", "fleet", "up", PAIR, "--connect", "tcp/127.0.0.1:7447"],
        ["-m", "fleet", "record"],
    ],
    ids=[
        "replay-without-file",
        "qualisys-bad-port",
        "motioncapture-unknown-type",
        "guard-bad-ros2-endpoint",
        "up",
        "record",
    ],
)
def test_argument_errors_are_exit_2_with_the_router_down(argv: list[str]) -> None:
    """A real start (no --dry-run), a client of a port where no router listens: the session
    would fail (exit 1), but the bad argument is found first."""
    nowhere = f"tcp/127.0.0.1:{free_port()}"
    zenoh_flags = ["--mode", "client", "--connect", nowhere, "--no-multicast-scouting"]
    extra = zenoh_flags if argv[2] != "up" else []
    done = subprocess.run(
        [sys.executable, *argv, *extra], capture_output=True, text=True, timeout=60, cwd=ROOT
    )
    assert done.returncode == 2, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr


@pytest.mark.parametrize("program", ["robot_agent", "robot_guard"])
def test_a_host_of_several_robots_dry_runs_without_a_session(program: str) -> None:
    run = subprocess.run(
        [sys.executable, "-m", program, PAIR, "--robot", "r1", "--robot", "r2", "--dry-run"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 0, run.stderr
    name = program.replace("_", "-")
    assert run.stdout.startswith(f"dry run: {name} r1,r2 of team pair"), run.stdout
    assert "in one process" in run.stdout

"""``fleet status`` against a live fleet on loopback: one robot e-stopped, one whose agent is
killed, one whose agent and guard run another fleet file; each flagged with its reason, the
fourth fine, exit 1. And secured: ``fleet status --tls`` under the router's access control."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import msgspec
import zenoh

from fleet.node.zsession import child_args
from fleet.wire import keys
from fleet.wire.messages import Frame
from lab.live.status import CLEAR
from tests.conftest import ROOT, Spawn, wait_until
from tests.live.procs import Processes, free_port, unique_fleet
from tests.live.test_estop import states

PAIR = ROOT / "deploy" / "scenarios" / "pair.toml"  # 4 robots, r1..r4
START = 40.0  # s for the processes to come up on a loaded 2-core machine
CHANGED = "control.kp=2.0"  # r3's agent and guard run the fleet file with this gain


def _scenario(tmp_path: Path, rate: float = 20.0, duration: float = 300.0) -> Path:
    """pair at ``rate`` Hz (less CPU for 10 processes), long enough never to end in a test."""
    text = PAIR.read_text().replace("rate = 50.0", f"rate = {rate}")
    text = text.replace("duration = 60.0", f"duration = {duration}")
    path = tmp_path / "pair.toml"
    path.write_text(text)
    return path


def fleet(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    argv = [sys.executable, "-m", "fleet", *args]
    return subprocess.run(
        argv, capture_output=True, text=True, timeout=timeout, cwd=ROOT, check=False
    )


def rows(screen: str) -> dict[str, tuple[bool, str]]:
    """Each robot's line of ``fleet status``: (flagged, the whole line)."""
    out = {}
    for line in screen.splitlines()[2:]:
        if not line.strip():
            break  # the processes follow
        words = line[1:].split()
        out[words[0]] = (line.startswith("!"), line)
    return out


def test_status_flags_the_e_stopped_the_killed_and_the_other_fleet_file(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, tmp_path: Path
) -> None:
    scenario = str(_scenario(tmp_path))
    common = child_args(router, fleet_name)
    spawn(["-m", "mocap_bridge", "--source", "sim", "--team", scenario, *common])
    agents = {}
    for robot in ("r1", "r2", "r3", "r4"):
        sets = ["--set", CHANGED] if robot == "r3" else []
        for module in ("robot_agent", "robot_guard"):
            child = spawn(["-m", module, scenario, "--robot", robot, *sets, *common])
            if module == "robot_agent":
                agents[robot] = child
    spawn(["-m", "sim", scenario, "--start-when-alive", *common])
    wait_until(lambda: len(states(bus, fleet_name)) == 4, START, "the four guards")

    # A just-opened session may take a while to hear every guard on a loaded machine: the
    # test gives fleet go 10 s (its default is 1 s) rather than fail on the machine's speed.
    go = fleet("go", "--connect", router, "--fleet", fleet_name, "--timeout", "10")
    assert go.returncode == 0, go.stdout + go.stderr
    active: list[list[str] | None] = [None]

    def on_frame(sample: zenoh.Sample) -> None:
        active[0] = msgspec.msgpack.decode(sample.payload.to_bytes(), type=Frame).active

    with bus.declare_subscriber(keys.frame(fleet_name), on_frame):
        wait_until(lambda: active[0] == ["r1", "r2", "r3", "r4"], START, "all four active")
        stop = fleet(
            "stop",
            "--robot",
            "r1",
            "--why",
            "test stop",
            "--connect",
            router,
            "--fleet",
            fleet_name,
        )
        assert stop.returncode == 0, stop.stdout + stop.stderr
        os.kill(agents["r2"].pid, signal.SIGKILL)  # our child, by its pid
        agents["r2"].wait(5.0)
        wait_until(lambda: active[0] == ["r3", "r4"], 10.0, "r1 and r2 out of the formation")

    status = fleet("status", "--connect", router, "--fleet", fleet_name)
    screen = status.stdout
    assert status.returncode == 1, screen + status.stderr
    got = rows(screen)
    assert list(got) == ["r1", "r2", "r3", "r4"], screen
    assert screen.splitlines()[0] == f"fleet {fleet_name}: 4 robots, 3 flagged", screen
    r1, r2, r3, r4 = (got[r] for r in ("r1", "r2", "r3", "r4"))
    assert r1[0], screen
    assert "ESTOP" in r1[1].split()
    assert r1[1].endswith("e-stopped: test stop; not active in the formation"), screen
    assert r2[0], screen
    assert "DEAD" in r2[1].split()
    assert "agent not alive" in r2[1], screen
    assert "e-stopped" not in r2[1]
    assert r3[0], screen
    assert "fleet file differs from the bridge's (agent " in r3[1], screen
    assert "guard " in r3[1].split("fleet file differs")[1]  # both of r3's run the other file
    assert "not active" not in r3[1]  # it drives: only its file is wrong
    assert not r4[0], screen
    assert r4[1].split()[:5] == ["r4", "up", "up", "armed", "ok"], screen
    assert "ms" in r4[1]  # its latency
    procs = screen.splitlines()[-3:]
    assert procs[0].startswith("  bridge "), screen
    assert " Hz, 6 bodies, fleet file " in procs[0]
    assert procs[1].startswith("  sim       truth at "), screen
    assert procs[2] == "  recorder  not running", screen

    watch = spawn(["-m", "fleet", "status", "--watch", "--interval", "0.5", "--connect", router,
                   "--fleet", fleet_name])  # fmt: skip
    heading = f"fleet {fleet_name}: 4 robots, 3 flagged"

    def settled() -> list[str]:
        """The whole screens (the last may be cut) that show what the one-shot status showed:
        the guards' states arrive by the query or their 1 Hz state, later on a loaded machine."""
        return [s for s in watch.output().split(CLEAR)[1:-1] if s.splitlines()[:1] == [heading]]

    wait_until(lambda: len(settled()) >= 2, 30.0, "two redraws of the settled screen")
    assert watch.stop(signal.SIGINT) == 0, watch.output()  # Ctrl-C is how --watch ends
    last = settled()[-1]
    assert rows(last)["r1"][1].endswith("e-stopped: test stop; not active in the formation")
    first = watch.output().split(CLEAR)[1]
    assert first.splitlines()[0].startswith(f"fleet {fleet_name}: 4 robots"), first


def test_status_over_tls_as_the_operator(tmp_path: Path) -> None:
    """``fleet up --secure`` (keys in OUT/keys, every process under the router's access
    control): ``fleet status --tls OUT/keys`` sees the whole fleet, nothing flagged, exit 0;
    without the operator's grants for status it would see no frames and flag the bridge."""
    scenario = _scenario(tmp_path, rate=20.0, duration=120.0)
    out = tmp_path / "run"
    listen = f"tcp/127.0.0.1:{free_port()}"
    name = unique_fleet("status-tls")
    procs = Processes()
    try:
        procs.start("-m", "fleet", "up", str(scenario), "--out", str(out), "--listen", listen,
                    "--fleet", name, "--secure")  # fmt: skip
        operator = out / "keys" / "operator.key"
        wait_until(operator.exists, START, "fleet up --secure to make its keys")
        screens: list[subprocess.CompletedProcess[str]] = []

        def fine() -> bool:
            screens.append(fleet("status", "--tls", str(out / "keys"), "--fleet", name))
            return screens[-1].returncode == 0

        try:
            wait_until(fine, 60.0, "a secured fleet status with nothing flagged")
        except AssertionError as err:
            last = screens[-1] if screens else None
            raise AssertionError(f"{err}:\n{last.stdout + last.stderr if last else ''}") from None
        screen = screens[-1].stdout
        assert screen.splitlines()[0] == f"fleet {name}: 4 robots, 0 flagged", screen
        assert sorted(rows(screen)) == ["r1", "r2", "r3", "r4"]
        assert "  recorder  recording" in screen.splitlines()
        partial = tmp_path / "partial"  # a robot's key files: no operator's among them
        shutil.copytree(out / "keys", partial)
        (partial / "operator.key").unlink()
        bad = fleet("status", "--tls", str(partial), "--fleet", name)
        assert bad.returncode == 2, bad.stdout + bad.stderr
        assert "operator.key is missing" in bad.stderr
    finally:
        logs = procs.close()
    assert "Traceback" not in logs, logs

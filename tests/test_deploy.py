"""The deploy/ files work as shipped.

- every systemd unit takes its settings from ``deploy/systemd/fleet.env`` and, with that file's
  values, its ExecStart passes the program's ``--dry-run`` (files, keys, endpoints checked, no
  session opened); the env file's paths exist;
- the units' ordering, restart and start-limit settings, and ``systemd-analyze verify``;
- each robot's zenoh-bridge-ros2dds configuration matches the fleet file and allows exactly
  that robot's cmd_vel;
- the ``fleet`` user of the units is the one ``deploy/sysusers.d`` creates.
"""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest
import zenoh

from fleet.config.loader import load_team
from fleet.config.rig import team_problem
from fleet.config.ros2dds import INTERFACE_KINDS, parse, render
from fleet.security import keydir
from fleet.security.names import tls_endpoint
from fleet.wire.ros2 import cmd_vel_key
from lab.cli import cli as fleet_cli
from mocap_bridge.process import cli as bridge_cli
from mocap_bridge.registry import load_rig  # the core's, and its [source] kind checked
from robot_agent.process import build_parser as agent_parser
from robot_agent.process import cli as agent_cli
from robot_guard.process import build_parser as guard_parser
from robot_guard.process import cli as guard_cli

ROOT = Path(__file__).resolve().parents[1]
SYSTEMD = ROOT / "deploy" / "systemd"
UNITS = sorted(SYSTEMD.glob("*.service"))
ENV_FILE = SYSTEMD / "fleet.env"
BRIDGE_CONFIGS = ROOT / "deploy" / "zenoh-bridge-ros2dds"
INSTALLED_ENV = "/etc/fleet/fleet.env"
ROS2DDS = "zenoh-bridge-ros2dds"

Cli = Callable[[Sequence[str] | None], int]
CLIS: dict[str, Cli] = {
    "robot-agent": agent_cli,
    "robot-guard": guard_cli,
    "mocap-bridge": bridge_cli,
    "fleet": fleet_cli,
}


def env() -> dict[str, str]:
    """``fleet.env``'s KEY=VALUE lines."""
    values = {}
    for raw in ENV_FILE.read_text().splitlines():
        text = raw.strip()
        if text and not text.startswith("#"):
            key, sep, value = text.partition("=")
            assert sep, raw
            assert re.fullmatch(r"[A-Z][A-Z0-9_]*", key), raw
            assert re.fullmatch(r"[^\s'\"]+", value), f"one word, no quotes: {raw}"
            values[key] = value
    return values


def unit_lines(unit: Path) -> list[str]:
    """The unit's lines, continuation lines joined."""
    return unit.read_text().replace("\\\n", " ").splitlines()


def setting(unit: Path, key: str) -> list[str]:
    return [ln.split("=", 1)[1].strip() for ln in unit_lines(unit) if ln.startswith(f"{key}=")]


def exec_start(unit: Path, values: dict[str, str] | None = None, robot: str = "r1") -> list[str]:
    """The unit's ExecStart as argv, ``%i`` as ``robot`` and ``${VAR}`` as the env file's value
    (each ``${VAR}`` one word, as systemd substitutes it)."""
    (line,) = setting(unit, "ExecStart")
    values = env() if values is None else values
    line = line.replace("%i", robot)
    for name in re.findall(r"\$\{([A-Z0-9_]+)\}", line):
        line = line.replace("${" + name + "}", values[name])
    return shlex.split(line)


@pytest.fixture
def lab(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> dict[str, str]:
    """The env file's values with FLEET_TLS_DIR a key directory made as on the lab PC; the
    working directory the units' (the repository); any Zenoh session fails the test."""
    values = env()
    keys = tmp_path / "keys"
    keydir.init(keys, str(ROOT / values["FLEET_FILE"]), fleet=values["FLEET_NAME"])
    values["FLEET_TLS_DIR"] = str(keys)
    monkeypatch.chdir(ROOT)

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("a dry run opened a zenoh session")

    monkeypatch.setattr(zenoh, "open", refuse)
    return values


def test_every_unit_reads_the_env_file_and_names_no_lab_file_itself() -> None:
    values = env()
    used: set[str] = set()
    for unit in UNITS:
        assert setting(unit, "EnvironmentFile") == [INSTALLED_ENV], unit.name
        (line,) = setting(unit, "ExecStart")
        used |= set(re.findall(r"\$\{([A-Z0-9_]+)\}", line))
        assert not re.search(r"\$[A-Z]", line.replace("${", "")), f"unbraced variable: {line}"
        for fixed in ("lab.toml", "qualisys-lab", "192.168.", "/etc/fleet/keys", "7448"):
            assert fixed not in line, f"{unit.name} hard-codes {fixed}"
    assert used == set(values), "every setting is used, and every variable set"


def test_the_env_files_paths_exist_and_agree_with_the_fleet_file() -> None:
    values = env()
    for key in ("FLEET_FILE", "RIG_FILE", "ROS2DDS_DIR"):
        assert (ROOT / values[key]).exists(), f"{key}={values[key]}"
    team = load_team(ROOT / values["FLEET_FILE"])
    assert team.name == values["FLEET_NAME"]
    assert team.router is not None
    assert tls_endpoint(team.router) == values["ROUTER"]
    rig = load_rig(ROOT / values["RIG_FILE"])
    assert team_problem(rig, [(r.id, r.body) for r in team.robots]) is None
    assert rig.rate == team.rate


@pytest.mark.parametrize(
    "unit", [u for u in UNITS if Path(exec_start(u)[0]).name in CLIS], ids=lambda u: u.name
)
def test_each_units_command_passes_its_dry_run(
    unit: Path, lab: dict[str, str], capsys: pytest.CaptureFixture[str]
) -> None:
    """The unit's command, for robot r1 (r5 too for a robot's unit), as systemd would run it."""
    robots = ("r1", "r5") if "@" in unit.name else ("r1",)
    for robot in robots:
        argv = exec_start(unit, lab, robot)
        program = Path(argv[0]).name
        code = CLIS[program]([*argv[1:], "--dry-run"])
        out, err = capsys.readouterr()
        assert (code, err) == (0, ""), err
        (line,) = out.splitlines()
        name = f"{program} {argv[1]}" if program == "fleet" else program
        assert line.startswith(f"dry run: {name} "), line
        if program != "fleet":  # the router listens where keys init said; the rest connect
            assert f"client of {lab['ROUTER']} as " in line, line
        if program == "robot-guard":
            assert f"through {lab['ROS2_ROUTER']}" in line, line
        if program.startswith("robot-"):
            assert line.split()[3] == robot, line


def test_units_are_ordered_after_what_they_need_and_never_locked_out() -> None:
    by_name = {u.name: u for u in UNITS}
    assert set(by_name) == {
        "fleet-router.service",
        "fleet-bridge.service",
        f"{ROS2DDS}@.service",
        "fleet-guard@.service",
        "fleet-agent@.service",
    }
    for unit in UNITS:
        assert setting(unit, "StartLimitIntervalSec") == ["0"], unit.name  # no start limit
        assert setting(unit, "User") == ["fleet"], unit.name
        (restart,) = setting(unit, "Restart")
        assert restart in ("always", "on-failure"), unit.name
        (delay,) = setting(unit, "RestartSec")
        assert 0.0 < float(delay) <= 2.0, unit.name
    guard, agent = by_name["fleet-guard@.service"], by_name["fleet-agent@.service"]
    ros2dds = f"{ROS2DDS}@%i.service"
    assert ros2dds in " ".join(setting(guard, "After"))
    assert ros2dds in " ".join(setting(guard, "Wants"))  # started with it, if there is one
    assert (setting(guard, "Nice"), setting(guard, "Restart")) == (["-10"], ["always"])
    after = " ".join(setting(agent, "After")).split()
    assert {ros2dds, "fleet-guard@%i.service"} <= set(after)
    assert "fleet-guard@%i.service" in " ".join(setting(agent, "Wants"))
    assert setting(agent, "Restart") == ["on-failure"]
    bridge = by_name["fleet-bridge.service"]
    assert setting(bridge, "Requires") == ["fleet-router.service"]
    assert "fleet-router.service" in setting(bridge, "After")


ROBOT_UNITS = [u for u in UNITS if "@" in u.name and not u.name.startswith(ROS2DDS)]
HARD = ("Requires", "Requisite", "BindsTo")  # a missing unit stops these from starting
# A skip here, a failure in CI (FLEET_REQUIRE_NETNS=1: tests/conftest.py), which installs it.
NEEDS_SYSTEMD_ANALYZE = pytest.mark.skipif(
    shutil.which("systemd-analyze") is None,
    reason="no systemd-analyze here (Debian's package systemd: .ci/run installs it)",
)


def test_no_robot_unit_needs_zenoh_bridge_ros2dds() -> None:
    """docs/hardware.md tells rmw_zenoh users to run no zenoh-bridge-ros2dds: a robot's own
    units may want it and start after it, never require it."""
    assert {u.name for u in ROBOT_UNITS} == {"fleet-guard@.service", "fleet-agent@.service"}
    text = (ROOT / "docs" / "hardware.md").read_text()
    assert re.search(r"run\s+no\s+zenoh-bridge-ros2dds", text), "the doc no longer says so"
    for unit in ROBOT_UNITS:
        for key in HARD:
            assert not any(ROS2DDS in value for value in setting(unit, key)), (unit.name, key)


@NEEDS_SYSTEMD_ANALYZE
def test_a_robots_units_start_where_no_zenoh_bridge_ros2dds_is_installed(tmp_path: Path) -> None:
    """A robot on rmw_zenoh: its units installed without zenoh-bridge-ros2dds@.service, systemd
    can still make each one's start job (``Requires=`` of a missing unit cannot)."""
    for unit in UNITS:
        if not unit.name.startswith(ROS2DDS):
            text = re.sub(
                r"^ExecStart=\S+", "ExecStart=/usr/bin/true", unit.read_text(), flags=re.M
            )
            (tmp_path / unit.name).write_text(text)
    for unit in ROBOT_UNITS:
        name = unit.name.replace("@.", "@r1.")
        done = subprocess.run(
            ["systemd-analyze", "verify", "--man=no", str(tmp_path / name)],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert (done.returncode, done.stdout + done.stderr) == (0, ""), name


def test_the_units_user_is_the_one_sysusers_creates() -> None:
    lines = [
        ln.split()
        for ln in (ROOT / "deploy" / "sysusers.d" / "fleet.conf").read_text().splitlines()
        if ln.strip() and not ln.startswith("#")
    ]
    assert [(ln[0], ln[1]) for ln in lines] == [("u", "fleet")]


@NEEDS_SYSTEMD_ANALYZE
def test_systemd_analyze_verify_finds_nothing_to_say(tmp_path: Path) -> None:
    """Every key is one systemd knows (the programs stand in for /usr/bin/true: they are not
    installed at /opt here)."""
    for unit in UNITS:
        text = re.sub(r"^ExecStart=\S+", "ExecStart=/usr/bin/true", unit.read_text(), flags=re.M)
        (tmp_path / unit.name).write_text(text)
    for unit in UNITS:
        name = unit.name.replace("@.", "@r1.")
        done = subprocess.run(
            ["systemd-analyze", "verify", "--man=no", str(tmp_path / name)],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert (done.returncode, done.stdout + done.stderr) == (0, ""), name


def test_each_robots_bridge_config_is_the_fleet_files() -> None:
    values = env()
    team = load_team(ROOT / values["FLEET_FILE"])
    configs = {p.stem: p for p in (ROOT / values["ROS2DDS_DIR"]).glob("*.json5")}
    assert set(configs) == set(team.ids)
    for robot in team.robots:
        text = configs[robot.id].read_text()
        assert text == render(team, robot.id, listen=values["ROS2_ROUTER"])
        config = zenoh.Config.from_json5(text)  # zenoh reads its part
        assert zenoh.Config.get_json(config, "mode") == '"router"'


def test_each_bridge_allows_exactly_its_robots_cmd_vel() -> None:
    values = env()
    team = load_team(ROOT / values["FLEET_FILE"])
    topics = {r.id: "/" + cmd_vel_key(r.namespace or "") for r in team.robots}
    for robot in team.robots:
        config = parse((ROOT / values["ROS2DDS_DIR"] / f"{robot.id}.json5").read_text())
        plugins = config["plugins"]
        assert isinstance(plugins, dict)
        allow = plugins["ros2dds"]["allow"]
        assert set(allow) == set(INTERFACE_KINDS)
        assert {k: v for k, v in allow.items() if v} == {"subscribers": [topics[robot.id]]}
        # As the bridge reads the list: each entry a regex that must match the whole name.
        (pattern,) = (re.compile(f"^{p}$") for p in allow["subscribers"])
        others = [t for r, t in topics.items() if r != robot.id]
        assert pattern.match(topics[robot.id])
        for name in [*others, f"/{robot.namespace}/camera/image_raw", "/cmd_vel"]:
            assert not pattern.match(name), name
        assert config["listen"] == {"endpoints": [values["ROS2_ROUTER"]]}
        assert values["ROS2_ROUTER"].startswith("tcp/127.0.0.1:")  # loopback only
        assert config["connect"] == {"endpoints": []}  # linked to no other router


def test_only_the_guard_unit_writes_to_the_base() -> None:
    """The agent's unit carries no ROS 2 flag (the agent has none); the guard's parses them."""
    for unit in UNITS:
        argv = exec_start(unit)
        if Path(argv[0]).name == "robot-agent":
            assert not [a for a in argv if a.startswith("--ros2")]
            agent_parser().parse_args(argv[1:])
    args = guard_parser().parse_args(["f.toml", "--robot", "r1", "--ros2-namespace", "tb3_1"])
    assert args.ros2_namespace == "tb3_1"


def test_the_guard_runs_under_a_watchdog_as_fleet_up_runs_it() -> None:
    """Type=notify with a watchdog of fleet up's period, fed by the main process only; killed
    with SIGKILL (a stopped process takes no SIGABRT) and started again within half a second."""
    from lab.live.up import WATCHDOG_PERIOD

    guard = SYSTEMD / "fleet-guard@.service"
    assert setting(guard, "Type") == ["notify"]
    assert setting(guard, "NotifyAccess") == ["main"]
    (watchdog,) = setting(guard, "WatchdogSec")
    assert float(watchdog) == WATCHDOG_PERIOD
    assert setting(guard, "WatchdogSignal") == ["SIGKILL"]
    assert setting(guard, "Restart") == ["always"]
    (delay,) = setting(guard, "RestartSec")
    assert float(delay) <= 0.5

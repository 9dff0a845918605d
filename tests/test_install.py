"""Installs by role (docs/install.md): a robot's computer needs only the core package.

- Importing ``robot_agent.process`` and ``robot_guard.process`` (and loading a fleet file) in a
  fresh interpreter loads no top-level module of an extra's packages: the packages are read
  from ``pyproject.toml``, their modules from the installed distributions.
- The core alone, installed with pip into a fresh venv (no extras), runs ``robot-guard`` and
  ``robot-agent`` against frames put by this test: the agent answers with commands, the armed
  guard passes a non-zero one to the base and to ROS 2 cmd_vel. Once per interpreter found:
  this one, and Python 3.10 (the oldest supported, ROS 2 Humble's) and 3.12 (Jazzy's), on PATH
  or under pyenv (the machine image has both under ``~/.pyenv/versions``; Debian 12 packages
  only 3.11). The venvs are built once per test session in a temporary folder (pip's cache
  makes the next ones quick). Where the package index can't be reached, or Python 3.10 or 3.12
  is missing, the test skips, unless ``FLEET_REQUIRE_NETNS=1`` (CI sets it) makes that a
  failure (``tests/conftest.py``): CI proves the Humble and Jazzy claims every run.
"""

from __future__ import annotations

import contextlib
import glob
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from importlib import metadata
from pathlib import Path
from typing import IO, Any

import msgspec
import pytest
import zenoh

from fleet.config.loader import load_scenario
from fleet.config.schema import Scenario
from fleet.node import exits
from fleet.node.extras import EXTRA_OF
from fleet.node.zsession import child_args
from fleet.wire import keys
from fleet.wire.messages import ENCODING, Body, Command, Frame, GuardState, encode
from fleet.wire.ros2 import TWIST, TYPESTORE, cmd_vel_key
from tests.conftest import ROOT, Recorder, wait_until
from tests.live.netns import REQUIRE, required

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10: the same parser, as a package
    import tomli as tomllib

PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
PAIR = ROOT / "deploy" / "scenarios" / "pair.toml"  # 4 robots, 2 targets, 50 Hz
ROBOT = "r1"
ENC = zenoh.Encoding(ENCODING)
PIP_TIMEOUT = 240.0  # s for one venv's pip install (about a minute with a cold cache)
START = 60.0  # s for a process to come up
# Besides this interpreter: the oldest supported Python (Ubuntu 22.04, ROS 2 Humble) and Ubuntu
# 24.04's (ROS 2 Jazzy); one that is this interpreter's version is covered by this-python.
OTHER_PYTHONS = tuple(
    f"python{v}" for v in ("3.10", "3.12") if v != f"{sys.version_info[0]}.{sys.version_info[1]}"
)
# What the package is built from: pyproject.toml, its readme and the packages it includes
SOURCES = (
    "pyproject.toml",
    PYPROJECT["project"]["readme"],
    *(p.rstrip("*") for p in PYPROJECT["tool"]["setuptools"]["packages"]["find"]["include"]),
)


def _name(requirement: str) -> str:
    """The distribution a requirement names, normalized (``qtm-rt>=3.0`` -> ``qtm-rt``)."""
    match = re.match(r"[A-Za-z0-9][A-Za-z0-9._-]*", requirement)
    assert match is not None, f"pyproject.toml: cannot read requirement {requirement!r}"
    return re.sub(r"[-_.]+", "-", match.group(0)).lower()


def extra_only_distributions() -> list[str]:
    """Every distribution an extra names that the core does not (this package's own
    ``encirclement-fleet[...]`` references left out)."""
    project = PYPROJECT["project"]
    core = {_name(r) for r in project["dependencies"]}
    extras = {_name(r) for reqs in project["optional-dependencies"].values() for r in reqs}
    return sorted(extras - core - {_name(project["name"])})


def top_level_modules(distributions: Sequence[str]) -> dict[str, str]:
    """Each top-level module of the installed ``distributions`` -> its distribution, from
    the files each installed (Python 3.10's ``packages_distributions`` reads only
    ``top_level.txt``, which recent wheels leave out)."""
    modules = {}
    for wanted in distributions:
        try:
            dist = metadata.distribution(wanted)
        except metadata.PackageNotFoundError:
            continue
        for file in dist.files or ():
            # pylab.py or _ext.cpython-310-x86_64-linux-gnu.so at the top, else a package
            # folder (mylib/...); *.dist-info/, ../../bin/ and __pycache__/ are none
            top = file.parts[0]
            name = top.partition(".")[0] if len(file.parts) == 1 else top
            if name.isidentifier() and not name.startswith("__"):
                modules[name] = wanted
    return modules


EXTRA_MODULES = top_level_modules(extra_only_distributions())

_PROBE = """
import json, sys
{code}
print(json.dumps(sorted({{m.partition(".")[0] for m in sys.modules}})))
"""


def loaded_after(code: str) -> list[str]:
    """The top-level modules in ``sys.modules`` after a fresh interpreter runs ``code``."""
    run = subprocess.run(
        [sys.executable, "-c", _PROBE.format(code=code)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
        check=True,
    )
    return list(json.loads(run.stdout.splitlines()[-1]))


AGENT_AND_GUARD = (
    "import robot_agent.process, robot_guard.process\n"
    "from fleet.config.loader import load_team\n"
    "load_team('deploy/fleets/lab.toml')\n"
    "robot_agent.process.build_parser().parse_args(['f.toml', '--robot', 'r1'])\n"
    "robot_guard.process.build_parser().parse_args(['f.toml', '--robot', 'r1'])"
)


def test_the_extras_modules_are_found_from_pyproject() -> None:
    """The list the next test checks against holds each extra's main module."""
    assert {"rerun", "matplotlib", "qtm_rt", "motioncapture", "pyarrow", "scipy"} <= set(
        EXTRA_MODULES
    )
    assert not {"zenoh", "msgspec", "numpy", "rosbags", "cryptography"} & set(EXTRA_MODULES)


def test_the_agent_and_the_guard_import_nothing_from_the_extras() -> None:
    loaded = loaded_after(AGENT_AND_GUARD)
    assert {m: EXTRA_MODULES[m] for m in loaded if m in EXTRA_MODULES} == {}


def test_the_probe_sees_an_extras_import() -> None:
    """The check above can fail: the same probe after importing the plots names matplotlib."""
    loaded = loaded_after(f"{AGENT_AND_GUARD}\nimport lab.viz.plots")
    assert {EXTRA_MODULES[m] for m in loaded if m in EXTRA_MODULES} == {"matplotlib"}


# --- The core alone, in a fresh venv --------------------------------------------------------


def find_python(version: str) -> str | None:
    """A Python ``version`` (e.g. "3.10") on this machine, on PATH or under pyenv, or None."""
    pyenv = Path(os.environ.get("PYENV_ROOT", Path.home() / ".pyenv"))
    wanted = tuple(int(part) for part in version.split("."))
    for candidate in [
        shutil.which(f"python{version}"),
        *sorted(glob.glob(str(pyenv / "versions" / f"{version}.*" / "bin" / f"python{version}"))),
    ]:
        if candidate is None:
            continue
        with contextlib.suppress(OSError, subprocess.SubprocessError):
            run = subprocess.run(
                [candidate, "-c", "import sys; print(*sys.version_info[:2])"],
                capture_output=True,
                text=True,
                timeout=30,
            )
            if run.returncode == 0 and tuple(map(int, run.stdout.split())) == wanted:
                return candidate
    return None


@pytest.fixture(scope="session")
def package_index() -> None:
    """Skip (or fail, under ``FLEET_REQUIRE_NETNS=1``) where pip can't reach the package index;
    asked once, quickly, before any install (pip itself would retry for minutes)."""
    run = subprocess.run(
        [sys.executable, "-m", "pip", "index", "versions", "msgspec", "--timeout", "10"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    if run.returncode == 0:
        return
    if required():
        pytest.fail(f"{REQUIRE} is set and pip can't reach the package index:\n{run.stderr}")
    pytest.skip(f"pip can't reach the package index (set {REQUIRE}=1 to fail instead)")


def _copy_sources(dest: Path) -> Path:
    """The files the package is built from, copied (pip builds in the source folder)."""
    for name in SOURCES:
        source = ROOT / name
        if source.is_dir():
            shutil.copytree(source, dest / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(source, dest / name)
    return dest


@pytest.fixture(scope="session")
def core_source(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _copy_sources(tmp_path_factory.mktemp("core-source"))


@pytest.fixture(scope="session", params=["this-python", *OTHER_PYTHONS])
def core_venv(
    request: pytest.FixtureRequest,
    tmp_path_factory: pytest.TempPathFactory,
    core_source: Path,
    package_index: None,
) -> Path:
    """The bin folder of a fresh venv with ``pip install SOURCE`` (the core, no extras)."""
    if request.param == "this-python":
        python = sys.executable
    else:
        version = request.param.removeprefix("python")
        found = find_python(version)
        if found is None:  # a failure under FLEET_REQUIRE_NETNS=1 (tests/conftest.py)
            pytest.skip(f"no Python {version} on this machine (on PATH or under pyenv)")
        python = found
    venv = tmp_path_factory.mktemp(f"core-{request.param}")
    subprocess.run([python, "-m", "venv", str(venv)], check=True, timeout=120)
    bin_dir = venv / "bin"
    started = time.monotonic()
    install = subprocess.run(
        [str(bin_dir / "python"), "-m", "pip", "install", "--quiet", str(core_source)],
        capture_output=True,
        text=True,
        timeout=PIP_TIMEOUT,
    )
    assert install.returncode == 0, f"pip install of the core:\n{install.stdout}{install.stderr}"
    print(f"core venv ({request.param}): pip install took {time.monotonic() - started:.1f} s")
    return bin_dir


class Child:
    """A console script of the venv in its own process group, output in a file; ended by its
    process id."""

    def __init__(self, argv: Sequence[str], log: Path) -> None:
        self.argv = list(argv)
        self.log = log
        self._out: IO[bytes] = log.open("wb")
        self.proc = subprocess.Popen(
            self.argv, stdout=self._out, stderr=subprocess.STDOUT, start_new_session=True
        )

    def stop(self) -> int:
        """SIGINT to its group, then SIGKILL after 10 s; the exit status."""
        if self.proc.poll() is None:  # not reaped: its pid (and group id) is still its own
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGINT)
        try:
            return self.proc.wait(10.0)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGKILL)
            return self.proc.wait(5.0)
        finally:
            self._out.close()

    def output(self) -> str:
        return self.log.read_text(errors="replace")


@pytest.fixture
def children() -> Iterator[list[Child]]:
    """Each child the test started is ended at teardown; its output is printed (pytest shows
    it when the test failed)."""
    started: list[Child] = []
    yield started
    for child in started:
        child.stop()
        print(f"----- {' '.join(child.argv)} (exit {child.proc.returncode})\n{child.output()}")


def _frame(scenario: Scenario, seq: int) -> Frame:
    """Every robot at its start pose and every target at the start of its path."""
    bodies = [
        Body(id=r.id, kind="robot", x=r.pose[0], y=r.pose[1], yaw=r.pose[2])
        for r in scenario.robots
    ]
    bodies += [
        Body(id=t.id, kind="target", x=t.path[0][1], y=t.path[0][2]) for t in scenario.targets
    ]
    return Frame(seq=seq, stamp=seq / scenario.rate, bodies=bodies, sent=time.time())


def _guard_state(bus: zenoh.Session, fleet: str) -> GuardState | None:
    for reply in bus.get(keys.guard(fleet, ROBOT), timeout=0.5):
        if reply.ok is not None:
            return msgspec.msgpack.decode(reply.ok.payload.to_bytes(), type=GuardState)
    return None


@pytest.mark.live
def test_the_core_alone_runs_an_agent_and_a_guard(
    core_venv: Path,
    router: str,
    bus: zenoh.Session,
    fleet_name: str,
    tmp_path: Path,
    children: list[Child],
) -> None:
    probe = (
        "import importlib.util, json\n"
        "print(json.dumps(sorted(m for m in {mods!r} if importlib.util.find_spec(m))))"
    )
    extras_there = subprocess.run(
        [str(core_venv / "python"), "-c", probe.format(mods=sorted(EXTRA_MODULES))],
        capture_output=True,
        text=True,
        cwd=tmp_path,  # not the checkout: only what the venv holds
        check=True,
        timeout=60,
    )
    assert json.loads(extras_there.stdout) == []  # the venv holds the core only

    namespace = f"{fleet_name}/tb3_1"
    scenario = load_scenario(PAIR)
    flags = child_args(router, fleet_name)
    client = ["--mode", "client", "--connect", router, "--no-multicast-scouting"]
    client += ["--fleet", fleet_name]
    with (
        Recorder(bus, keys.cmd(fleet_name, ROBOT)) as cmds,
        Recorder(bus, keys.base(fleet_name, ROBOT)) as base,
        Recorder(bus, cmd_vel_key(namespace)) as cmd_vel,
    ):
        for script, extra in (
            ("robot-guard", ["--ros2-namespace", namespace]),
            ("robot-agent", []),
        ):
            argv = [str(core_venv / script), str(PAIR), "--robot", ROBOT, *extra, *flags]
            children.append(Child(argv, tmp_path / f"{script}.log"))
        wait_until(lambda: _guard_state(bus, fleet_name) is not None, START, "the guard's answer")

        go = subprocess.run(
            [str(core_venv / "fleet"), "go", "--robot", ROBOT, "--timeout", "10", *client],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert go.returncode == 0, go.stdout + go.stderr  # the core's fleet go, confirmed

        def armed_with_agent() -> bool:
            state = _guard_state(bus, fleet_name)
            return state is not None and state.armed and state.agent_alive

        wait_until(armed_with_agent, START, "the guard armed and seeing the agent")
        seq = 0

        def answered() -> list[Command]:
            return [c for c in cmds.decoded(Command) if c.frame_seq > 0]

        def driving() -> bool:
            nonlocal seq
            seq += 1
            bus.put(keys.frame(fleet_name), encode(_frame(scenario, seq)), encoding=ENC)
            time.sleep(1.0 / scenario.rate)
            moving = [c for c in base.decoded(Command) if (c.v, c.w) != (0.0, 0.0)]
            twists: list[Any] = [
                TYPESTORE.deserialize_cdr(s.payload, TWIST) for s in cmd_vel.samples()
            ]
            turning = [t for t in twists if (t.linear.x, t.angular.z) != (0.0, 0.0)]
            # The agent's command reaches the guard on their own link and this test's bus
            # through the router, so the base can move before the bus sees an answer (one
            # fresh-clone CI run): frames go on until both are seen.
            return bool(moving and turning and answered())

        wait_until(driving, 30.0, "a non-zero command at the base and on cmd_vel, and here")
        assert any((c.v, c.w) != (0.0, 0.0) for c in answered())
        for child in children:
            assert child.stop() == 0, child.output()


@pytest.mark.live
def test_without_an_extra_a_command_says_which_to_install(
    core_venv: Path, router: str, fleet_name: str
) -> None:
    """In the core venv, ``fleet record`` (the [viz] extra) and mocap-bridge's qualisys source
    (the [mocap] extra) each end with one line naming the extra, not a traceback; ``fleet
    --help`` and the operator's commands (status, stop, go) run (tests/test_core_cli.py checks
    the same with the extras blocked)."""
    for argv in (["--help"], ["status", "--help"], ["stop", "--help"], ["go", "--help"]):
        ran = subprocess.run(
            [str(core_venv / "fleet"), *argv], capture_output=True, text=True, timeout=60
        )
        assert (ran.returncode, ran.stderr) == (0, ""), (argv, ran.stderr)
    fleet = subprocess.run(
        [str(core_venv / "fleet"), "record", "--help"], capture_output=True, text=True, timeout=60
    )
    assert fleet.returncode == exits.FAILURE, fleet.stdout + fleet.stderr
    assert re.fullmatch(
        r"fleet record needs the \[viz\] extra \(no module '(rerun|pyarrow|matplotlib)' here\): "
        r"pip install 'encirclement-fleet\[viz\]' \(docs/install.md\)\n",
        fleet.stderr,
    ), fleet.stderr
    bridge = subprocess.run(
        [
            str(core_venv / "mocap-bridge"),
            "--source",
            "qualisys",
            "127.0.0.1",
            "--rig",
            str(ROOT / "deploy" / "rigs" / "qualisys-lab.toml"),
            *child_args(router, fleet_name),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bridge.returncode == exits.USAGE, bridge.stdout + bridge.stderr
    assert "--source qualisys needs the [mocap] extra (no module 'qtm_rt' here)" in bridge.stderr
    assert "Traceback" not in bridge.stderr


def test_each_extras_module_is_in_the_extra_it_names() -> None:
    """fleet.node.extras.EXTRA_OF (what the one-line errors say) agrees with pyproject.toml."""
    extras = PYPROJECT["project"]["optional-dependencies"]

    def distributions(extra: str) -> set[str]:
        names = set()
        for requirement in extras[extra]:
            inner = re.fullmatch(r"encirclement-fleet\[(.*)\]", requirement)
            if inner is None:
                names.add(_name(requirement))
            else:
                for each in inner.group(1).split(","):
                    names |= distributions(each.strip())
        return names

    assert {
        module: extra
        for module, extra in EXTRA_OF.items()
        if EXTRA_MODULES.get(module) not in distributions(extra)
    } == {}

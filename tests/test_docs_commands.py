"""Every command docs/hardware.md shows is run or checked here, so the page cannot drift.

The commands are the lines of the page's ``sh`` code blocks (``\\`` continuations joined), with
``$VAR`` the value in ``deploy/systemd/fleet.env`` (what the units run with) and the key
directories a scratch one made by the page's own ``fleet keys init`` line:

- a long-running command of ours (``robot-agent``, ``robot-guard``, ``mocap-bridge``,
  ``fleet-sim``, ``fleet router``, ``fleet record``, ``fleet up``) runs with ``--dry-run``: exit
  0 and its one line, with no Zenoh session opened (``zenoh.open`` fails the test);
- ``fleet keys init`` runs for real; ``scripts/ros2dds_configs.py`` writes the configurations
  again and they must be the shipped ones; any other ``fleet`` command has its flags parsed;
- a line ending in ``# hardware only`` runs another tool (systemctl, ros2, chronyc, scp, ...):
  not run, but the ``deploy/`` files, the units, robot ids, key files and ROS 2 topics it names
  must exist. Any other program on a line is a failure: mark it, or make it ours.

On every page (docs/*.md and README.md), a command of ours against the lab's fleet (it names
the lab's fleet file, router or keys) that joins a fleet by name gives ``--fleet`` with the
fleet file's name: without it the program joins fleet ``default`` and hears nothing.
"""

from __future__ import annotations

import argparse
import re
import shlex
import sys
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import pytest
import zenoh

from fleet.config.loader import load_team
from lab.cli import build_parser as fleet_parser
from lab.entry import cli as fleet_cli
from mocap_bridge.process import build_parser as bridge_parser
from mocap_bridge.process import cli as bridge_cli
from robot_agent.process import build_parser as agent_parser
from robot_agent.process import cli as agent_cli
from robot_guard.process import build_parser as guard_parser
from robot_guard.process import cli as guard_cli
from sim.process import build_parser as sim_parser
from sim.process import cli as sim_cli
from tests.test_deploy import env

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10: the same parser, as a package
    import tomli as tomllib


ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "hardware.md"
HARDWARE = "# hardware only"
OPERATOR_KEYS = "~/.fleet-keys"  # the operator's copy of their files, on the lab PC
LONG_RUNNING = {"robot-agent", "robot-guard", "mocap-bridge", "fleet-sim", "router", "record", "up"}

Cli = Callable[[Sequence[str] | None], int]
CLIS: dict[str, Cli] = {
    "robot-agent": agent_cli,
    "robot-guard": guard_cli,
    "mocap-bridge": bridge_cli,
    "fleet-sim": sim_cli,
    "fleet": fleet_cli,
}


@dataclass(frozen=True)
class Command:
    text: str  # as on the page, continuations joined, its trailing comment dropped
    hardware: bool  # marked "# hardware only"

    def words(self, values: dict[str, str]) -> list[str]:
        """The command's words, ``$VAR`` substituted (the operator's ``~/.fleet-keys`` as
        ``$FLEET_TLS_DIR``), ``sudo [-u USER]`` and ``.venv/bin/`` dropped."""
        text = self.text.replace(OPERATOR_KEYS, "$FLEET_TLS_DIR")
        for name in sorted(values, key=len, reverse=True):
            text = text.replace("${" + name + "}", values[name]).replace("$" + name, values[name])
        words = shlex.split(text)
        if words[:1] == ["sudo"]:
            words = words[3:] if words[1:2] == ["-u"] else words[1:]
        return [w.removeprefix(".venv/bin/") for w in words]


def commands(page: Path = PAGE) -> Iterator[Command]:
    """The page's commands, in order."""
    for block in re.findall(r"^ *```sh\n(.*?)^ *```", page.read_text(), flags=re.M | re.S):
        for line in block.replace("\\\n", " ").splitlines():
            text, _, comment = line.strip().partition("   #")
            if text and not text.startswith("#"):
                yield Command(" ".join(text.split()), f"#{comment}".startswith(HARDWARE))


def ours() -> list[Command]:
    return [c for c in commands() if not c.hardware]


@pytest.fixture(scope="module")
def keys(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The key directory, made by the page's own ``fleet keys init`` line."""
    directory = tmp_path_factory.mktemp("keys") / "lab"
    values = env() | {"FLEET_TLS_DIR": str(directory)}
    inits = [c for c in ours() if c.words(values)[:3] == ["fleet", "keys", "init"]]
    assert len(inits) == 1
    assert fleet_cli(inits[0].words(values)[1:]) == 0
    return directory


@pytest.fixture
def values(keys: Path, monkeypatch: pytest.MonkeyPatch) -> dict[str, str]:
    """fleet.env's values, the key folder the scratch one; run from the checkout, where any
    Zenoh session fails the test."""
    monkeypatch.chdir(ROOT)

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("a documented command opened a zenoh session")

    monkeypatch.setattr(zenoh, "open", refuse)
    return env() | {"FLEET_TLS_DIR": str(keys)}


def test_the_page_has_commands_of_each_kind() -> None:
    programs = {c.words(env())[0] for c in ours()}
    assert {"fleet", "robot-agent", "robot-guard", "mocap-bridge", "python"} <= programs
    assert any(c.hardware for c in commands())


def test_every_line_is_ours_or_marked_hardware_only() -> None:
    for command in ours():
        program = command.words(env())[0]
        assert program in CLIS or command.text.startswith(".venv/bin/python scripts/"), (
            f"not ours, mark it '{HARDWARE}': {command.text}"
        )


def test_our_long_running_commands_pass_their_dry_run(
    values: dict[str, str], capsys: pytest.CaptureFixture[str]
) -> None:
    capsys.readouterr()  # what keys init printed
    ran = set()
    for command in ours():
        words = command.words(values)
        name = words[1] if words[0] == "fleet" else words[0]
        if name not in LONG_RUNNING:
            continue
        argv = words[1:] if "--dry-run" in words else [*words[1:], "--dry-run"]
        code = CLIS[words[0]](argv)
        out, err = capsys.readouterr()
        assert (code, err) == (0, ""), f"{command.text}: {err}"
        (line,) = out.splitlines()
        assert line.startswith("dry run: "), line
        ran.add(name)
    assert {"robot-agent", "robot-guard", "mocap-bridge", "router", "record"} <= ran


def test_our_other_fleet_commands_parse(values: dict[str, str]) -> None:
    parser = fleet_parser()
    known = {
        name
        for action in parser._actions
        if isinstance(action, argparse._SubParsersAction)
        for name in action.choices
    }
    parsed = set()
    for command in ours():
        words = command.words(values)
        if words[0] != "fleet" or words[1] in LONG_RUNNING or words[1:3] == ["keys", "init"]:
            continue
        assert words[1] in known, f"{command.text}: fleet has no subcommand {words[1]!r}"
        parser.parse_args(words[1:])  # SystemExit(2) on a flag it does not take
        parsed.add(words[1])
    assert {"check-rig", "status", "go", "stop"} <= parsed


def test_the_documented_config_writer_writes_the_shipped_configs(
    values: dict[str, str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from scripts.ros2dds_configs import main

    (command,) = [c for c in ours() if "ros2dds_configs.py" in c.text]
    words = command.words(values | {"ROS2DDS_DIR": str(tmp_path)})
    assert main(words[2:]) == 0
    capsys.readouterr()
    shipped = ROOT / env()["ROS2DDS_DIR"]
    written = {p.name: p.read_text() for p in tmp_path.glob("*.json5")}
    assert written == {p.name: p.read_text() for p in shipped.glob("*.json5")}


def test_hardware_lines_name_only_what_exists() -> None:
    values = env()
    team = load_team(ROOT / values["FLEET_FILE"])
    units = {p.name for p in (ROOT / "deploy" / "systemd").glob("*.service")}
    checked = 0
    for command in commands():
        if not command.hardware:
            continue
        words = command.words(values)
        for word in words:
            if word.startswith("deploy/"):
                assert (ROOT / word).exists(), f"{command.text}: {word}"
                checked += 1
            for member in re.findall(r"(?:agent|guard)-([^./\s]+)\.(?:pem|key)", word):
                assert member in team.ids, f"{command.text}: keys of {member}"
        if "systemctl" in words:
            verb = words.index("systemctl") + 1
            names = [w for w in words[verb + 1 :] if not w.startswith("-") and w != "KILL"]
            for name in names:
                if name in ("chrony",):
                    continue
                base, at, robot = name.partition("@")
                assert (f"{base}@.service" if at else f"{base}.service") in units, name
                assert not at or robot in team.ids, name
                checked += 1
    assert checked >= 10


def test_every_topic_and_robot_on_the_page_is_the_fleet_files() -> None:
    """``/tb3_1/cmd_vel`` anywhere on the page (prose included) is a robot's namespace, and every
    ``--robot ID``, ``@ID`` unit and ``ID.json5`` a robot of the fleet file."""
    team = load_team(ROOT / env()["FLEET_FILE"])
    text = PAGE.read_text()
    namespaces = {r.namespace for r in team.robots}
    found = re.findall(r"/([A-Za-z0-9_]+)/cmd_vel", text)
    topics = [t for t in found if not t.isupper()]  # NS, NAMESPACE: placeholders
    assert topics
    assert set(topics) <= namespaces
    robots = re.findall(r"(?:--robot |@|/)(r\d+)\b", text)
    assert set(robots) <= set(team.ids)


def test_the_extras_the_page_installs_exist() -> None:
    extras_named = {
        e
        for c in commands()
        for group in re.findall(r"\.\[([a-z,]+)\]", c.text)
        for e in group.split(",")
    }
    assert extras_named
    optional = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"
    ]
    assert extras_named <= set(optional)


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces as hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def test_every_link_within_the_page_has_its_heading() -> None:
    text = PAGE.read_text()
    anchors = {_slug(h) for h in re.findall(r"^#+ (.+)$", text, flags=re.M)}
    links = re.findall(r"\]\(#([^)]+)\)", text)
    assert len(links) >= 11  # the checklist's, at least
    assert set(links) <= anchors


def test_the_pages_table_of_settings_is_the_env_file() -> None:
    rows = re.findall(r"^\| `([A-Z][A-Z0-9_]*)` \| `([^`]*)` \|", PAGE.read_text(), flags=re.M)
    assert dict(rows) == env()


# ---------------------------------------------------------------------------------------------
# Every page: a command against the lab's fleet names it.

PAGES = [*sorted((ROOT / "docs").glob("*.md")), ROOT / "README.md"]
NO_FLEET = {("fleet", "router")}
"""Commands whose ``--fleet`` does nothing: a router carries every fleet's keys (a secured one
the rules its ``router.json5`` was written with)."""


def _fleet_paths(
    parser: argparse.ArgumentParser, path: tuple[str, ...]
) -> Iterator[tuple[str, ...]]:
    """The command paths (``("fleet", "keys", "init")``) under ``parser`` that take ``--fleet``
    (a parser whose flags are added when it parses, ``fleet record``'s, is filled first)."""
    filled = getattr(parser, "filled", None)
    if filled is not None:
        filled()
    if any("--fleet" in a.option_strings for a in parser._actions):
        yield path
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _fleet_paths(sub, (*path, name))


def fleet_users() -> set[tuple[str, ...]]:
    """Every program and ``fleet`` subcommand that joins a fleet by its name (``--fleet``)."""
    parsers = {
        "fleet": fleet_parser(),
        "robot-agent": agent_parser(),
        "robot-guard": guard_parser(),
        "mocap-bridge": bridge_parser(),
        "fleet-sim": sim_parser(),
    }
    return {p for name, parser in parsers.items() for p in _fleet_paths(parser, (name,))} - NO_FLEET


def the_lab(values: dict[str, str]) -> tuple[str, list[str]]:
    """The lab fleet's name and what on a command line says it is meant for that fleet: its
    fleet file, its router's host, its key directories."""
    team = load_team(ROOT / values["FLEET_FILE"])
    assert team.router is not None
    host = team.router.split("/", 1)[1].rsplit(":", 1)[0]
    return team.name, [values["FLEET_FILE"], host, values["FLEET_TLS_DIR"], OPERATOR_KEYS]


def fleet_of(words: Sequence[str]) -> str | None:
    """The value of the command's ``--fleet`` (``--fleet X`` or ``--fleet=X``), None without."""
    for k, word in enumerate(words):
        if word == "--fleet" and k + 1 < len(words):
            return words[k + 1]
        if word.startswith("--fleet="):
            return word.split("=", 1)[1]
    return None


def unnamed_fleet_commands(pages: Sequence[Path]) -> list[str]:
    """The commands of ``pages`` that run against the lab's fleet (they name its fleet file,
    router or keys) as a program that joins a fleet by name, without ``--fleet`` of that name:
    the program would join fleet ``default``, where the lab's fleet is not. A ``--dry-run``
    opens no session and is left out."""
    values = env()
    name, markers = the_lab(values)
    users = fleet_users()
    found = []
    for page in pages:
        for command in commands(page):
            if command.hardware:
                continue
            # other pages put a comment after one space: shlex drops it as a comment
            uncommented = shlex.join(shlex.split(command.text, comments=True))
            words = Command(uncommented, command.hardware).words(values)
            path = next(
                (p for p in sorted(users, key=len, reverse=True) if tuple(words[: len(p)]) == p),
                None,
            )
            if path is None or "--dry-run" in words:
                continue
            if any(m in w for w in words for m in markers) and fleet_of(words) != name:
                found.append(f"{page.name}: {command.text}")
    return found


def test_the_programs_that_join_a_fleet_by_name_are_known() -> None:
    users = fleet_users()
    assert {("robot-agent",), ("robot-guard",), ("mocap-bridge",), ("fleet-sim",)} <= users
    assert {("fleet", s) for s in ("up", "record", "stop", "go", "status")} <= users
    assert ("fleet", "keys", "init") in users


def test_every_command_against_the_lab_fleet_names_it_with_fleet() -> None:
    """hardware.md's fleet is ``lab`` ($FLEET_NAME): a documented command of ours that reaches
    it without ``--fleet lab`` joins fleet ``default`` and hears nothing (issue 22)."""
    assert unnamed_fleet_commands(PAGES) == []


def test_the_rule_catches_a_command_without_fleet_and_passes_one_with_it(tmp_path: Path) -> None:
    page = tmp_path / "page.md"
    page.write_text(
        "```sh\n"
        ".venv/bin/fleet status --connect $ROUTER --tls ~/.fleet-keys --watch\n"
        ".venv/bin/fleet stop --tls ~/.fleet-keys --connect $ROUTER --fleet $FLEET_NAME\n"
        ".venv/bin/fleet go --tls ~/.fleet-keys --connect $ROUTER --fleet default\n"
        ".venv/bin/robot-agent deploy/fleets/lab.toml --robot r1 \\\n"
        "    --connect tcp/192.168.1.10:7447\n"
        ".venv/bin/mocap-bridge --rig $RIG_FILE --team $FLEET_FILE --dry-run\n"
        ".venv/bin/fleet router --tls $FLEET_TLS_DIR --lease 0.5\n"
        "fleet up deploy/scenarios/paper-test5.toml --out out/up\n"
        "```\n"
    )
    assert unnamed_fleet_commands([page]) == [
        "page.md: .venv/bin/fleet status --connect $ROUTER --tls ~/.fleet-keys --watch",
        "page.md: .venv/bin/fleet go --tls ~/.fleet-keys --connect $ROUTER --fleet default",
        "page.md: .venv/bin/robot-agent deploy/fleets/lab.toml --robot r1 --connect "
        "tcp/192.168.1.10:7447",
    ]


# ---------------------------------------------------------------------------------------------
# The key recipes: what the units read ends as their user's.

KEY_PAGES = [ROOT / "docs" / "hardware.md", ROOT / "docs" / "security.md"]
UNIT_USER = "fleet"  # User= of every unit (tests/test_deploy.py checks it)


def _simple(words: Sequence[str]) -> list[tuple[str | None, list[str]]]:
    """A shell line's simple commands (split at ``&&``, ``||``, ``|``, ``;``), each as
    (the user ``sudo -u`` runs it as, else None; its words without ``sudo`` and ``.venv/bin/``);
    ``ssh [-t] HOST 'CMD'`` is taken as CMD, run on HOST."""
    parts: list[list[str]] = [[]]
    for word in words:
        if word in ("&&", "||", "|", ";"):
            parts.append([])
        else:
            parts[-1].append(word)
    out: list[tuple[str | None, list[str]]] = []
    for part in parts:
        user = None
        if part[:2] == ["sudo", "-u"]:
            user, part = part[2], part[3:]
        elif part[:1] == ["sudo"]:
            part = part[1:]
        part = [w.removeprefix(".venv/bin/") for w in part]
        if part[:1] == ["ssh"]:
            host = next(k for k, w in enumerate(part) if k > 0 and not w.startswith("-"))
            out += _simple(shlex.split(" ".join(part[host + 1 :])))
        elif part:
            out.append((user, part))
    return out


def _into(word: str, folder: str) -> bool:
    """Whether ``word`` (a path, or ``HOST:PATH``) is ``folder`` or in it."""
    path = word.split(":", 1)[1] if ":" in word and not word.startswith("/") else word
    return path.rstrip("/") == folder or path.startswith(folder + "/")


def keys_left_unreadable(pages: Sequence[Path]) -> list[str]:
    """The commands of ``pages`` that leave files in the units' key folder ($FLEET_TLS_DIR) that
    the units' user may not own: an ``install`` into it without ``-o fleet``; a ``cp``, ``scp``,
    ``mv``, ``rsync`` or ``tar -x`` into it with no ``chown`` to fleet after it on the line (the
    copier owns what they write); ``fleet keys init`` of it run as anyone but fleet."""
    values = env()
    folder = values["FLEET_TLS_DIR"]
    found = []
    for page in pages:
        for command in commands(page):
            text = command.text
            for name in sorted(values, key=len, reverse=True):
                text = text.replace("$" + name, values[name])
            steps = _simple(shlex.split(text, comments=True))
            for k, (user, words) in enumerate(steps):
                program = words[0]
                chowned = any(
                    w[0] == "chown" and any(a.split(":")[0] == UNIT_USER for a in w[1:])
                    for _, w in steps[k + 1 :]
                )
                owner = words[words.index("-o") + 1] if "-o" in words[:-1] else None
                into = _into(words[-1], folder)
                untar = (
                    program == "tar"
                    and "-C" in words[:-1]
                    and _into(words[words.index("-C") + 1], folder)
                    and any(w.startswith("-") and "x" in w for w in words)
                )
                init = words[:3] == ["fleet", "keys", "init"] and _into(words[3], folder)
                bad = (
                    (program == "install" and into and owner != UNIT_USER)
                    or (program in ("cp", "scp", "mv", "rsync") and into and not chowned)
                    or (untar and not chowned)
                    or (init and user != UNIT_USER)
                )
                if bad:
                    found.append(f"{page.name}: {' '.join(words)}")
    return found


def test_the_key_recipes_leave_the_units_keys_to_their_user() -> None:
    """security.md's recipe left root-owned 0600 keys that ``User=fleet`` cannot read, against
    hardware.md's (issue 22): both pages' recipes now end with the keys fleet's."""
    assert keys_left_unreadable(KEY_PAGES) == []
    assert any("-o fleet" in c.text for p in KEY_PAGES for c in commands(p))


def test_the_key_recipe_rule_catches_a_copy_the_units_cannot_read(tmp_path: Path) -> None:
    page = tmp_path / "page.md"
    page.write_text(
        "```sh\n"
        "fleet keys init /etc/fleet/keys --team deploy/fleets/lab.toml --fleet lab\n"
        "sudo -u fleet fleet keys init /etc/fleet/keys --team deploy/fleets/lab.toml --fleet lab\n"
        "ssh tb3-1 install -d -m 700 /etc/fleet/keys\n"
        "scp -p /etc/fleet/keys/{ca.pem,agent-r1.key} tb3-1:/etc/fleet/keys/\n"
        "ssh -t tb3-1 'sudo install -m 600 -o fleet -g fleet ~/k/* /etc/fleet/keys/'\n"
        "sudo tar -c ca.pem | ssh tb3-1 'sudo tar -C /etc/fleet/keys -xp'\n"
        "sudo tar -c ca.pem | ssh tb3-1 'sudo tar -C /etc/fleet/keys -xp && sudo chown -R "
        "fleet:fleet /etc/fleet/keys'\n"
        "sudo install -m 600 -o $USER /etc/fleet/keys/ca.pem ~/.fleet-keys/\n"
        "```\n"
    )
    assert keys_left_unreadable([page]) == [
        "page.md: fleet keys init /etc/fleet/keys --team deploy/fleets/lab.toml --fleet lab",
        "page.md: install -d -m 700 /etc/fleet/keys",
        "page.md: scp -p /etc/fleet/keys/{ca.pem,agent-r1.key} tb3-1:/etc/fleet/keys/",
        "page.md: tar -C /etc/fleet/keys -xp",
    ]


# ---------------------------------------------------------------------------------------------
# protocol.md's outside-tool example runs, on the core install's packages alone.

PROTOCOL = ROOT / "docs" / "protocol.md"
EXAMPLE_HEADING = "## Driving the agents from an outside tool"
EXAMPLE_ROUTER = "tcp/127.0.0.1:7447"
EXAMPLE_KEY = "fleet/default/"


def protocol_example() -> str:
    """The ``python`` block of protocol.md's section on driving the agents from a tool."""
    section = PROTOCOL.read_text().split(EXAMPLE_HEADING, 1)[1].split("\n## ", 1)[0]
    (code,) = re.findall(r"^```python\n(.*?)^```", section, flags=re.M | re.S)
    return str(code)


def core_modules() -> set[str]:
    """The top-level modules of the core package's dependencies (pyproject's dependencies)."""
    from importlib.metadata import packages_distributions

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    names = {re.split(r"[<>=!~; \[]", d, maxsplit=1)[0].lower() for d in project["dependencies"]}
    return {
        module
        for module, dists in packages_distributions().items()
        if any(d.lower() in names for d in dists)
    }


def test_the_protocol_example_imports_only_the_core_installs() -> None:
    import ast

    tree = ast.parse(protocol_example())
    imported = {
        alias.name.split(".")[0]
        for node in ast.walk(tree)
        if isinstance(node, ast.Import)
        for alias in node.names
    } | {
        (node.module or "").split(".")[0]
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom)
    }
    outside = imported - set(sys.stdlib_module_names) - core_modules()
    assert not outside, f"protocol.md's example imports {outside}, which the core does not install"
    assert {"zenoh", "msgspec"} <= imported


def test_the_protocol_example_puts_a_frame_the_agents_decode(
    router: str, bus: zenoh.Session, fleet_name: str
) -> None:
    """The example as written, pointed at the test router and a fleet of its own: what it puts
    is a ``Frame`` with its bodies."""
    from fleet.wire.messages import Frame
    from tests.conftest import Recorder, wait_until

    code = protocol_example()
    assert code.count(EXAMPLE_ROUTER) == 1
    assert code.count(EXAMPLE_KEY) == 1
    code = code.replace(EXAMPLE_ROUTER, router).replace(EXAMPLE_KEY, f"fleet/{fleet_name}/")
    with Recorder(bus, f"fleet/{fleet_name}/mocap/frame") as seen:
        exec(compile(code, str(PROTOCOL), "exec"), {"__name__": "protocol_example"})
        wait_until(lambda: len(seen) > 0, 5.0, "the example's frame at the router")
        (frame,) = seen.decoded(Frame)
        assert seen.samples()[0].encoding == "application/msgpack"
    assert (frame.seq, frame.stamp) == (1, 0.02)
    assert [(b.id, b.kind) for b in frame.bodies] == [("r1", "robot"), ("t1", "target")]

"""The ``fleet`` command: eval (lockstep), up (live), record, view, compare, router, bench,
keys (TLS keys and the router's access control), stop and go (the e-stop).

:func:`cli` parses, runs one ``cmd_*`` (each hands parsed values to the typed function that
does the work: :func:`lab.live.up.main`, :func:`lab.live.recorder.main`, ...) and maps
errors to the exit codes of :mod:`fleet.node.exits`. A bad input is one line on stderr,
``fleet COMMAND: ...``; the log lines of ``up``, ``record`` and ``router`` are ``[NAME] ...``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from fleet.node import exits
from lab import cli_args
from lab.bench.command import cmd_bench
from lab.cli_args import ENGINES as ENGINES  # re-exported: the parser's constants
from lab.cli_args import RRD_NAME as RRD_NAME

if TYPE_CHECKING:  # each command imports what it needs when it runs (zenoh, numpy, rerun, ...)
    from fleet.config.schema import Scenario
    from lab.eval.evaluate import Evaluation
    from lab.eval.metrics import Report

_COLUMNS = (
    ("scenario", 14, "{}"),
    ("method", 9, "{}"),
    ("filter", 6, "{}"),
    ("n_t", 3, "{}"),
    ("n_r", 3, "{}"),
    ("d", 4, "{:.1f}"),
    ("e_At", 7, "{:.4f}"),
    ("paper", 7, "{}"),
    ("e_g", 7, "{:.4f}"),
    ("paper", 7, "{}"),
    ("e_A set", 7, "{:.4f}"),
    ("e_g set", 7, "{:.4f}"),
    ("clear", 5, "{:.2f}"),
    ("coll", 4, "{}"),
    ("e_c set", 7, "{:.4f}"),
    ("touch", 5, "{}"),
)
# With --engine pybullet or both: which world ran, and its frames with an engine contact
# between robots or a robot and a target ("-" for the kinematic engine, which has none).
_ENGINE_COLUMNS = (("engine", 9, "{}"), ("phys", 4, "{}"))


def format_row(report: Report, engines: bool = False) -> str:
    """One Table II-style row: ours, and the paper's published value beside it when known;
    ``engines``: with the engine and its physical contacts at the end."""
    from lab.eval.paper import TABLE_II

    paper = TABLE_II.get((report.scenario, report.method))
    values = (
        report.scenario,
        report.method,
        "on" if report.safety else "off",
        report.n_t,
        report.n_r,
        report.d,
        report.e_At,
        f"{paper.e_At:.4f}" if paper else "-",
        report.e_g,
        f"{paper.e_g:.4f}" if paper else "-",
        report.e_A_settled,
        report.e_g_settled,
        report.min_clearance_settled,
        report.collisions,
        report.e_c_settled,
        report.target_contacts
        + report.robot_contacts
        + report.arena_violations
        + report.obstacle_contacts,
    )
    columns: tuple[tuple[str, int, str], ...] = _COLUMNS
    cells_in: tuple[object, ...] = values
    if engines:
        phys = "-" if report.physical_contacts is None else report.physical_contacts
        cells_in, columns = (*values, report.engine, phys), _COLUMNS + _ENGINE_COLUMNS
    cells = (
        fmt.format(v).rjust(width) for (_, width, fmt), v in zip(columns, cells_in, strict=True)
    )
    return "  ".join(cells)


def format_reformation(report: Report) -> list[str]:
    """One line per change of the active set (``[[dropouts]]``), below the run's row."""
    from lab.eval.metrics import REFORMED_E_A

    lines = []
    for r in report.reformation:
        reform = "never" if r.reform_s is None else f"after {r.reform_s:.2f} s"
        lines.append(
            f"  {report.scenario} t = {r.t:.2f} s: active {' '.join(r.active)} "
            f"({len(r.active)} of {report.n_r}), max goal jump {r.max_goal_jump_m:.3f} m, "
            f"e_A <= {REFORMED_E_A} rad {reform}, {r.contacts} contact frames"
        )
    return lines


def format_header(engines: bool = False) -> str:
    columns = _COLUMNS + _ENGINE_COLUMNS if engines else _COLUMNS
    return "  ".join(name.rjust(width) for name, width, _ in columns)


def write_report(report: Report, path: Path) -> None:
    import msgspec

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(msgspec.json.format(msgspec.json.encode(report), indent=2) + b"\n")


def _load_all(paths: Sequence[str], overrides: Sequence[str]) -> list[Scenario]:
    from fleet.config.loader import ConfigError, load_scenario

    scenarios = [load_scenario(p, overrides) for p in paths]
    seen: dict[str, str] = {}
    for path, s in zip(paths, scenarios, strict=True):
        if s.name in seen:
            raise ConfigError(path, "name", f"{s.name!r} is also the name of {seen[s.name]}")
        seen[s.name] = path
    return scenarios


def _filter_variants(scenarios: list[Scenario], choice: str) -> list[tuple[Scenario, str]]:
    """Each scenario with the safety filter as ``--filter`` asks (on, off, or both: off first,
    the paper's law as published, then on), and where its outputs go below ``--out``."""
    import msgspec

    out: list[tuple[Scenario, str]] = []
    for s in scenarios:
        if choice == "file":  # the file's own [safety] enabled, after --set
            out.append((s, ""))
            continue
        for enabled in {"off": (False,), "on": (True,), "both": (False, True)}[choice]:
            variant = msgspec.structs.replace(
                s, safety=msgspec.structs.replace(s.safety, enabled=enabled)
            )
            suffix = "" if enabled or choice == "off" else "-nofilter"
            out.append((variant, suffix))
    return out


def cmd_eval(args: argparse.Namespace) -> int:
    from lab.eval.evaluate import evaluate
    from lab.eval.metrics import FrameMetrics
    from lab.live.progress import Progress

    overrides = list(args.set)
    if args.method is not None:
        overrides.append(f"control.method={args.method}")
    scenarios = _load_all(args.scenarios, overrides)
    choice = args.filter
    if choice is None:  # --set safety.enabled=... says which; else both
        given = any(o.partition("=")[0].strip() == "safety.enabled" for o in overrides)
        choice = "file" if given else "both"
    runs = _filter_variants(scenarios, choice)
    engines = list(ENGINES) if args.engine == "both" else [args.engine]
    wide = engines != ["kinematic"]
    print(format_header(wide), flush=True)
    progress = Progress()
    for n, (s, suffix) in enumerate(runs, start=1):

        def show(k: int, t: float, m: FrameMetrics, s: Scenario = s, n: int = n) -> None:
            progress.update(
                f"[{n}/{len(runs)}] {s.name}: t = {t:.1f}/{s.duration:g} s, frame {k + 1}, "
                f"e_A {m.e_A:.4f} rad, e_g {float(m.g_error.mean()):.4f} m"
            )

        for engine in engines:
            evaluation = evaluate(s, on_frame=show, engine=engine)
            progress.done()
            print(format_row(evaluation.report, wide), flush=True)
            for line in format_reformation(evaluation.report):
                print(line, flush=True)
            if args.out is not None:
                out = Path(args.out) if len(scenarios) == 1 else Path(args.out) / s.name
                tail = suffix + ("-pybullet" if len(engines) > 1 and engine == "pybullet" else "")
                write_run(s, evaluation, out.with_name(out.name + tail))
    return exits.OK


def write_run(scenario: Scenario, evaluation: Evaluation, out: Path) -> None:
    """DIR/report.json, DIR/run.rrd, DIR/series.npz and DIR/summary.png of a lockstep run."""
    from lab.eval.series import FILE_NAME as SERIES_NAME
    from lab.eval.series import SUMMARY_NAME, from_trace, scene_fields
    from lab.viz.plots import summary_figure
    from lab.viz.recording import RunLogger, log_trace, open_recording

    ids = [r.id for r in scenario.robots]
    write_report(evaluation.report, out / "report.json")
    rec = open_recording(
        scenario.name,
        ids,
        out=out / RRD_NAME,
        recording_id=f"{scenario.name}-eval-{time.time_ns()}",
    )
    log_trace(RunLogger.of(rec, scenario), evaluation.trace)
    rec.disconnect()
    series = from_trace(
        evaluation.trace,
        scenario=scenario.name,
        method=scenario.control.method,
        d=scenario.control.d,
        robot_ids=ids,
        **scene_fields(scenario),
    )
    series.save(out / SERIES_NAME)
    summary_figure(series, out / SUMMARY_NAME)


def cmd_record(args: argparse.Namespace) -> int:
    import zenoh

    from fleet.config.loader import load_team
    from fleet.node import dryrun
    from fleet.node.zsession import operator_config
    from fleet.security import names
    from lab.live import recorder

    team = load_team(args.team) if args.team is not None else None
    try:
        args.connect, viewer = recorder.split_connect(args.connect)
        if viewer is not None and args.spawn:
            raise ValueError("--spawn and --connect URL: choose one viewer")
        if args.out is None and viewer is None and not args.spawn:
            raise ValueError("nowhere to record: give --out FILE.rrd, --spawn or --connect URL")
        config = operator_config(args, names.RECORDER, team)
    except (ValueError, zenoh.ZError) as err:
        print(f"fleet record: {err}", file=sys.stderr)
        return exits.USAGE
    if args.dry_run:
        where = [w for w in (args.out, viewer, "a spawned viewer" if args.spawn else None) if w]
        robots = f"team {team.name}" if team is not None else "the robots of the first frame"
        dryrun.say(
            "fleet record",
            f"fleet {args.fleet} ({robots}) to {' and '.join(where)}, {dryrun.session(config)}",
        )
        return exits.OK
    recorder.main(
        config,
        args.fleet,
        out=Path(args.out) if args.out else None,
        spawn=args.spawn,
        connect=viewer,
        team=team,
        stats_path=Path(args.stats) if args.stats else None,
    )
    return exits.OK


def cmd_view(args: argparse.Namespace) -> int:
    import subprocess

    path = Path(args.recording)
    if not path.is_file():
        print(f"fleet view: {path}: no such file", file=sys.stderr)
        return exits.USAGE
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        print(
            f"fleet view: no display here. Copy {path} to a machine with one and run "
            f"`rerun {path.name}` (pip install rerun-sdk==0.41.*), or serve it to a browser "
            f"from here with `rerun --web-viewer {path}` and open the address it prints.",
            file=sys.stderr,
        )
        return exits.FAILURE
    return subprocess.call([sys.executable, "-m", "rerun", str(path)])


def cmd_compare(args: argparse.Namespace) -> int:
    from lab.eval.series import RunSeries
    from lab.viz.plots import compare_figure

    try:
        a, b = RunSeries.load(Path(args.run_a)), RunSeries.load(Path(args.run_b))
    except (FileNotFoundError, KeyError, ValueError) as err:
        print(f"fleet compare: {err}", file=sys.stderr)
        return exits.USAGE
    labels = (args.label_a, args.label_b) if args.label_a and args.label_b else None
    compare_figure(a, b, Path(args.out), labels=labels)
    print(f"fleet compare: wrote {args.out}", file=sys.stderr)
    return exits.OK


def cmd_up(args: argparse.Namespace) -> int:
    import zenoh

    from fleet.config.loader import load_scenario
    from fleet.node import dryrun, realtime
    from fleet.node.zsession import zenoh_config
    from fleet.security.names import tls_endpoint
    from fleet.wire.keys import check_name
    from lab.live import recorder, up

    if args.agents_per_process > 1 and args.secure:
        print(
            "fleet up: --agents-per-process > 1 with --secure: each agent and guard is a member "
            "with its own certificate, and a process shows one",
            file=sys.stderr,
        )
        return exits.USAGE
    viewer = ["--spawn"] if args.spawn else ["--connect", args.connect] if args.connect else []
    try:  # what fleet up checks before it starts anything (exit 2)
        if args.connect and not args.connect.startswith(recorder.VIEWER_SCHEMES):
            raise ValueError(
                f"--connect takes a rerun viewer URL (rerun+http://...), got {args.connect!r}: "
                "fleet up runs its own router, at --listen"
            )
        check_name("fleet name", args.fleet)
        zenoh_config(mode="router", listen=[args.listen])
        if args.secure:
            tls_endpoint(args.listen)
        if (refused := realtime.refused(args.realtime)) is not None:
            raise ValueError(refused)
    except (ValueError, zenoh.ZError) as err:
        print(f"fleet up: {err}", file=sys.stderr)
        return exits.USAGE
    if args.dry_run:
        scenario = load_scenario(args.scenario)
        n = len(scenario.robots)
        secured = " (mutual TLS, fresh keys)" if args.secure else ""
        dryrun.say(
            "fleet up",
            f"{args.scenario}: router on {args.listen}{secured}, "
            f"sim, bridge, recorder to {Path(args.out) / RRD_NAME}, {n} agents and {n} guards "
            f"(restart {args.restart}{', armed' if not args.no_arm else ', not armed'}"
            f"{'' if args.realtime is None else f', agents at SCHED_FIFO {args.realtime}'}), "
            f"fleet {args.fleet}, x{args.speed:g}",
        )
        return exits.OK
    return up.main(
        args.scenario,
        speed=args.speed,
        out=Path(args.out),
        listen=args.listen,
        fleet_name=args.fleet,
        restart=args.restart,
        viewer=viewer,
        arm=not args.no_arm,
        secure=args.secure,
        engine=args.engine,
        per_process=args.agents_per_process,
        realtime=args.realtime,
    )


def cmd_scenarios(args: argparse.Namespace) -> int:
    """``fleet scenarios random``: write the groups' scenario files and print their paths.
    The generator is pure stdlib (lab.eval.groups), imported here, when it runs."""
    from lab.eval.groups import random_groups, scenario_text

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        print(f"fleet scenarios random: --out {out}: not a directory", file=sys.stderr)
        return exits.USAGE
    out.mkdir(parents=True, exist_ok=True)
    for group in random_groups(args.seed, args.count):
        path = out / f"{group.name}.toml"
        path.write_text(scenario_text(group), encoding="utf-8")
        print(path)
    return exits.OK


def cmd_router(args: argparse.Namespace) -> int:
    import zenoh

    from fleet.node import dryrun
    from fleet.node.loop import StopFlag
    from lab.live import router

    stop = StopFlag()
    try:
        config, listen = router.router_config(args)
    except (ValueError, zenoh.ZError) as err:
        print(f"fleet router: {err}", file=sys.stderr)
        return exits.USAGE
    if args.dry_run:
        secured = f" (mutual TLS, access control of {args.tls}/router.json5)" if args.tls else ""
        dryrun.say("fleet router", f"{dryrun.session(config).removeprefix('router ')}{secured}")
        return exits.OK
    return router.main(config, listen, stop=stop)


def cmd_keys(args: argparse.Namespace) -> int:
    """``fleet keys init`` / ``fleet keys add``: print the files written. Imported here, so no
    other command loads cryptography."""
    from fleet.security import keydir

    directory = Path(args.dir)
    try:
        if args.keys_command == "init":
            written = keydir.init(
                directory,
                args.team,
                fleet=args.fleet,
                listen=args.listen,
                force=args.force,
                days=args.days,
            )
        else:
            written = keydir.add(directory, args.robot, team_file=args.team, days=args.days)
    except keydir.KeyDirError as err:
        print(f"fleet keys {args.keys_command}: {err}", file=sys.stderr)
        return exits.USAGE
    for path in written:
        print(path)
    return exits.OK


class _Parser(argparse.ArgumentParser):
    """A parser whose flags may come from a module that needs an extra: ``fill(parser)`` adds
    them (and imports it) only when this subcommand is parsed, so ``fleet --help`` and the
    other commands run on the core install (docs/install.md)."""

    def __init__(
        self,
        *args: Any,
        fill: Callable[[argparse.ArgumentParser], None] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, **kwargs)
        self._fill = fill

    def filled(self) -> _Parser:
        """This parser with its flags added (``fill`` run, once): what parsing it does first,
        and what a tool that reads the flags (the docs' test) asks for."""
        if self._fill is not None:
            fill, self._fill = self._fill, None
            fill(self)
        return self

    def parse_known_args(self, *args: Any, **kwargs: Any) -> Any:
        return super(_Parser, self.filled()).parse_known_args(*args, **kwargs)


Fill = Callable[[argparse.ArgumentParser], None]
Command = Callable[[argparse.Namespace], int]


HELP_ELSEWHERE = {
    "stop": "e-stop robots (latched until fleet go)",
    "go": "arm robots (release)",
    "status": "one screen of a live fleet: each robot's agent, guard, e-stop, mocap, formation, "
    "command, latency and fleet file; the bridge, sim and recorder",
    "check-rig": "check a rig's axes against the live mocap: push +x, push +y, turn ccw",
}
"""The ``--help`` lines of the commands whose modules (zenoh, the mocap registry) hold them:
:data:`lab.live.estop.HELP`, ... (tests/test_core_cli.py holds them equal), spelled here so
that ``fleet --help`` imports none of those modules."""

COMMANDS: tuple[tuple[str, str, Fill, Command | None], ...] = (
    ("eval", "run scenarios in lockstep and report Table II metrics", cli_args.eval_args, cmd_eval),
    (
        "up",
        "run a scenario live: router, sim, bridge, one agent and guard per robot",
        cli_args.up_args,
        cmd_up,
    ),
    (
        "record",
        "record a live fleet into rerun (file, viewer or both)",
        cli_args.record_args,
        cmd_record,
    ),
    ("view", "open the rerun viewer on a recording", cli_args.view_args, cmd_view),
    (
        "compare",
        "overlay two runs (their --out directories) in a PNG",
        cli_args.compare_args,
        cmd_compare,
    ),
    ("stop", HELP_ELSEWHERE["stop"], cli_args.stop_args, None),
    ("go", HELP_ELSEWHERE["go"], cli_args.go_args, None),
    ("status", HELP_ELSEWHERE["status"], cli_args.status_args, None),
    ("check-rig", HELP_ELSEWHERE["check-rig"], cli_args.check_rig_args, None),
    (
        "router",
        "run a Zenoh router alone (multi-machine setups)",
        cli_args.router_args,
        cmd_router,
    ),
    (
        "keys",
        "make the fleet's TLS keys and the router's access-control config (docs/security.md)",
        cli_args.keys_args,
        cmd_keys,
    ),
    (
        "scenarios",
        "write scenario files: random unseen groups",
        cli_args.scenarios_args,
        cmd_scenarios,
    ),
    ("bench", "benchmarks that print JSON figures", cli_args.bench_args, cmd_bench),
)
"""Each subcommand, in ``fleet --help``'s order: its help line, what adds its flags (when it is
parsed: :class:`_Parser`) and what runs it (None: its module's flags name that themselves)."""


def _filler(fill: Fill, command: Command | None) -> Fill:
    def add(parser: argparse.ArgumentParser) -> None:
        fill(parser)
        if command is not None:
            parser.set_defaults(func=command)

    return add


def build_parser() -> argparse.ArgumentParser:
    """The ``fleet`` parser: each subcommand's flags are added when it is parsed, so that
    building it imports only :mod:`lab.cli_args` (``fleet --help`` imports no zenoh)."""
    parser = _Parser(prog="fleet", description=__doc__)
    sub = cast(
        "argparse._SubParsersAction[argparse.ArgumentParser]",
        parser.add_subparsers(dest="command", required=True, parser_class=_Parser),
    )
    for name, help_line, fill, command in COMMANDS:
        sub.add_parser(name, help=help_line, fill=_filler(fill, command))
    return parser


def _log_name(command: str) -> str:
    """The name in the log lines of each subcommand that logs; ``bench`` logs only through the
    ``fleet up`` runs it makes. Imports only the module the command runs anyway."""
    if command in ("up", "bench"):
        from lab.live.up import NAME

        return NAME
    if command == "record":
        from lab.live.recorder import NAME

        return NAME
    if command == "router":
        from lab.live.router import NAME

        return NAME
    return "fleet"


def _raised(err: BaseException, module: str, name: str) -> bool:
    """Whether ``err`` is ``module.name`` (an exception class); False when ``module`` was never
    imported, so nothing can have raised it."""
    found = sys.modules.get(module)
    return found is not None and isinstance(err, getattr(found, name))


def cli(argv: Sequence[str] | None = None) -> int:
    """``fleet``: parse, run the subcommand; its exit status."""
    from fleet.node.loop import setup_logging

    args = build_parser().parse_args(argv)
    setup_logging(_log_name(args.command))
    try:
        code: int = args.func(args)
    except KeyboardInterrupt:
        return exits.INTERRUPTED
    except Exception as err:  # the errors of the modules the command imported when it ran
        if _raised(err, "fleet.config.loader", "ConfigError"):
            print(f"fleet {args.command}: {err}", file=sys.stderr)
            return exits.USAGE
        if _raised(err, "zenoh", "ZError"):
            print(f"fleet {args.command}: zenoh: {err}", file=sys.stderr)
            return exits.FAILURE
        raise
    return code


if __name__ == "__main__":
    sys.exit(cli())

"""The ``fleet`` command: eval (lockstep), up (live), record, view, compare, router, bench,
keys (TLS keys and the router's access control), stop and go (the e-stop).

:func:`cli` parses, runs one ``cmd_*`` (each hands parsed values to the typed function that
does the work: :func:`lab.live.up.main`, :func:`lab.live.recorder.main`, ...) and maps
errors to the exit codes of :mod:`fleet.node.exits`. A bad input is one line on stderr,
``fleet COMMAND: ...``; the log lines of ``up``, ``record`` and ``router`` are ``[NAME] ...``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import msgspec
import zenoh

from fleet.config.loader import ConfigError, load_scenario, load_team
from fleet.node import dryrun, exits, realtime
from fleet.node.argtypes import positive_float, positive_int
from fleet.node.loop import StopFlag, setup_logging
from fleet.node.zsession import DEFAULT_ROUTER, add_zenoh_args, operator_config, zenoh_config
from fleet.security import names
from fleet.security.names import tls_endpoint
from fleet.wire.keys import DEFAULT_FLEET, check_name
from lab.live import check_rig, estop, status

if TYPE_CHECKING:  # each command imports what it needs when it runs (numpy, rerun, ...)
    from fleet.config.schema import Scenario
    from lab.eval.evaluate import Engine, Evaluation
    from lab.eval.metrics import Report

ENGINES: tuple[Engine, ...] = ("kinematic", "pybullet")
"""The worlds of ``--engine``: :data:`lab.eval.evaluate.ENGINES` (tests/test_cli.py holds them
equal), spelled here so that building the parser imports no numpy."""
RRD_NAME = "run.rrd"
""":data:`lab.live.up.RRD_NAME` (held equal the same way)."""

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
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(msgspec.json.format(msgspec.json.encode(report), indent=2) + b"\n")


def _load_all(paths: Sequence[str], overrides: Sequence[str]) -> list[Scenario]:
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


def cmd_bench(args: argparse.Namespace) -> int:
    if args.realtime is not None and not (args.what == "transport" and args.cases is not None):
        print("fleet bench: --realtime is for transport --cases", file=sys.stderr)
        return exits.USAGE
    # Each case imports what only it needs (numpy, the sim, qtm-rt) when asked for.
    if args.what == "transport" and args.cases is not None:
        from lab.bench.transport import bench_transport, parse_cases

        try:
            cases = parse_cases(args.cases)
        except ValueError as err:
            print(f"fleet bench transport: {err}", file=sys.stderr)
            return exits.USAGE
        if (refused := realtime.refused(args.realtime)) is not None:
            print(f"fleet bench transport: {refused}", file=sys.stderr)
            return exits.USAGE
        result = bench_transport(
            duration=args.duration, secure=args.secure, cases=cases, realtime=args.realtime
        )
    elif args.what == "transport":
        from lab.bench.transport import bench_transport

        result = bench_transport(duration=args.duration, secure=args.secure)
    elif args.what == "record":
        from lab.bench.recorder import bench_record

        result = bench_record(duration=args.duration)
    elif args.what == "multihost":
        from lab.bench.multihost import UnavailableError, bench_multihost

        try:
            result = bench_multihost(repeats=args.repeats)
        except UnavailableError as err:
            print(f"fleet bench multihost: {err}", file=sys.stderr)
            return exits.FAILURE
    elif args.what == "timing":
        from lab.bench.timing import bench_timing

        result = bench_timing(repeats=args.repeats)
    elif args.what == "qualisys":
        from lab.bench.qualisys import bench_qualisys

        result = bench_qualisys(repeats=args.repeats)
    elif args.what == "soak":
        from lab.bench.soak import DEFAULT_SCENARIO, bench_soak

        try:
            result = bench_soak(args.minutes, args.scenario or DEFAULT_SCENARIO)
        except (FileNotFoundError, ValueError) as err:
            print(f"fleet bench soak: {err}", file=sys.stderr)
            return exits.USAGE
    elif args.what == "faults" and args.case == "forged-frame-seq":
        from lab.bench.faults import bench_forged

        trials = 30 if args.trials is None else args.trials
        robots = 3 if args.robots is None else args.robots
        if trials < 1 or robots < 3:
            print("fleet bench faults: --trials must be >= 1, --robots >= 3", file=sys.stderr)
            return exits.USAGE
        result = bench_forged(trials, robots)
    elif args.what == "faults" and args.case == "hung":
        from lab.bench.faults import bench_hung

        trials = 30 if args.trials is None else args.trials
        robots = 3 if args.robots is None else args.robots
        if trials < 1 or robots < 1:
            print("fleet bench faults --case hung: --trials and --robots >= 1", file=sys.stderr)
            return exits.USAGE
        result = bench_hung(trials, robots, guard_nice=args.guard_nice)
    elif args.what == "faults":
        from lab.bench.faults import bench_faults

        trials = 100 if args.trials is None else args.trials
        if trials < 0 or args.reform_trials < 0 or args.stop_trials < 0:
            print(
                "fleet bench faults: --trials, --reform-trials and --stop-trials must be >= 0",
                file=sys.stderr,
            )
            return exits.USAGE
        robots = 7 if args.robots is None else args.robots
        if robots < 3:
            print("fleet bench faults: --robots must be >= 3", file=sys.stderr)
            return exits.USAGE
        result = bench_faults(
            trials,
            args.reform_trials,
            robots,
            guard_nice=args.guard_nice,
            stop_trials=args.stop_trials,
        )
    elif args.what == "sim":
        from lab.bench.sim import bench_sim

        result = bench_sim(args.engine, duration=args.duration)
    elif args.what == "groups":
        from lab.bench.groups import bench_groups

        if args.count is not None and args.count < 0:
            print("fleet bench groups: --count must be >= 0", file=sys.stderr)
            return exits.USAGE
        result = bench_groups(
            count=200 if args.count is None else args.count, seed=args.seed, workers=args.workers
        )
    elif args.what == "estop":
        from lab.bench.guard import bench_guard

        trials = 20 if args.trials is None else args.trials
        robots = 20 if args.robots is None else args.robots
        if trials < 1 or robots < 1:
            print("fleet bench estop: --trials and --robots must be >= 1", file=sys.stderr)
            return exits.USAGE
        result = bench_guard(robots, trials, args.guard_nice)
    else:
        from lab.bench.control import bench_control

        result = bench_control(iterations=args.iterations)
    print(json.dumps(result, indent=2))
    return exits.OK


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


def _add_scenarios_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    scen = sub.add_parser("scenarios", help="write scenario files: random unseen groups")
    scen_sub = scen.add_subparsers(dest="scenarios_command", required=True)
    rnd = scen_sub.add_parser(
        "random",
        help="random groups: 1-8 targets, compact to 6:1, drifting and splitting at up to "
        "0.15 m/s, 3-10 robots on a ring",
        description="Write DIR/random-SEED-K.toml for K = 0 .. N-1: group K of SEED is the same "
        "file, byte for byte, whatever N (lab.eval.groups). `fleet eval DIR/*.toml` runs them.",
    )
    rnd.add_argument("--seed", type=int, required=True, metavar="S", help="the groups' seed")
    rnd.add_argument(
        "--count", type=positive_int, default=20, metavar="N", help="groups (default 20)"
    )
    rnd.add_argument("--out", required=True, metavar="DIR", help="where the files go")
    scen.set_defaults(func=cmd_scenarios)


def cmd_router(args: argparse.Namespace) -> int:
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


def _add_keys_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    keys_p = sub.add_parser(
        "keys",
        help="make the fleet's TLS keys and the router's access-control config (docs/security.md)",
    )
    keys_sub = keys_p.add_subparsers(dest="keys_command", required=True)
    init_p = keys_sub.add_parser(
        "init",
        help="a CA, a key and certificate per member, and DIR/router.json5",
        description="Write DIR/ca.pem, DIR/ca.key (0600; it never leaves the operator's "
        "machine), DIR/CN.pem and DIR/CN.key (0600) for router, bridge, sim, recorder, "
        "operator and each robot's agent-ID and guard-ID, and DIR/router.json5: the router's "
        "Zenoh config with mutual TLS and least-privilege access control.",
    )
    init_p.add_argument("dir", metavar="DIR", help="the key directory (new or empty)")
    init_p.add_argument("--team", required=True, metavar="FILE", help="fleet or scenario file")
    init_p.add_argument(
        "--fleet",
        help="fleet name, the key prefix fleet/NAME/ the rules cover (default: the fleet file's "
        f"name, as its processes take it; {DEFAULT_FLEET} for a scenario)",
    )
    init_p.add_argument(
        "--listen",
        metavar="ENDPOINT",
        help="the router's endpoint, put on tls/ (default: the fleet file's router, else "
        "127.0.0.1:7447)",
    )
    init_p.add_argument("--force", action="store_true", help="overwrite a non-empty DIR")
    add_p = keys_sub.add_parser(
        "add",
        help="keys for a robot added to the fleet file later; rewrites DIR/router.json5",
    )
    add_p.add_argument("dir", metavar="DIR", help="a key directory made by fleet keys init")
    add_p.add_argument("--robot", required=True, metavar="ID", help="the new robot's id")
    add_p.add_argument(
        "--team", metavar="FILE", help="fleet file (default: the one keys init was given)"
    )
    for p in (init_p, add_p):
        p.add_argument(
            "--days", type=positive_int, default=365, help="certificate validity (default: 365)"
        )
    keys_p.set_defaults(func=cmd_keys)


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


def _record_args(rec: argparse.ArgumentParser) -> None:
    from lab.live import recorder  # rerun: the [viz] extra

    recorder.add_args(rec)
    dryrun.add_dry_run(rec)
    add_zenoh_args(rec)
    rec.set_defaults(func=cmd_record)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="fleet", description=__doc__)
    sub = cast(
        "argparse._SubParsersAction[argparse.ArgumentParser]",
        parser.add_subparsers(dest="command", required=True, parser_class=_Parser),
    )

    ev = sub.add_parser("eval", help="run scenarios in lockstep and report Table II metrics")
    ev.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="scenario TOML files")
    ev.add_argument(
        "--method", choices=("hull", "center", "clearance"), help="override control.method"
    )
    ev.add_argument(
        "--filter",
        choices=("both", "on", "off"),
        default=None,
        help="the safety filter: each scenario without it (the paper's law as published) and "
        "with it (default: both, unless --set safety.enabled=... chooses; with both, the "
        "filter-on run writes DIR and the filter-off one DIR-nofilter)",
    )
    ev.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario value, e.g. --set control.kp=2 (repeatable)",
    )
    ev.add_argument(
        "--out",
        metavar="DIR",
        help="write report.json, run.rrd, series.npz and summary.png to DIR (DIR/<name>/ for "
        "several scenarios)",
    )
    ev.add_argument(
        "--engine",
        choices=(*ENGINES, "both"),
        default="kinematic",
        help="the world the robots move in: kinematic (exact unicycles, the default), pybullet "
        "(TurtleBot3 bodies, wheels and contacts: sim/physics.py; needs pybullet) or both, "
        "each scenario in each (with both, the pybullet run writes DIR-pybullet)",
    )
    ev.set_defaults(func=cmd_eval)

    live = sub.add_parser(
        "up", help="run a scenario live: router, sim, bridge, one agent and guard per robot"
    )
    live.add_argument("scenario", metavar="SCENARIO", help="scenario TOML file")
    live.add_argument(
        "--speed", type=positive_float, default=1.0, help="times faster than real time"
    )
    live.add_argument(
        "--out",
        metavar="DIR",
        default="out/up",
        help="where run.rrd, report.json, series.npz and summary.png go (default out/up)",
    )
    view = live.add_mutually_exclusive_group()
    view.add_argument("--spawn", action="store_true", help="also open a live rerun viewer")
    view.add_argument("--connect", metavar="URL", help="also stream to a running rerun viewer")
    live.add_argument(
        "--listen",
        default=DEFAULT_ROUTER,
        metavar="ENDPOINT",
        help=f"where the router listens; outside clients connect here (default {DEFAULT_ROUTER})",
    )
    live.add_argument(
        "--fleet",
        default=DEFAULT_FLEET,
        help=f"fleet name, the key prefix fleet/NAME/ (default: {DEFAULT_FLEET}; a scenario "
        "names no fleet)",
    )
    live.add_argument(
        "--restart",
        choices=("never", "on-failure"),
        default="never",
        help="restart an agent or guard that dies (after a short back-off; a restarted guard "
        "is disarmed until fleet go)",
    )
    live.add_argument(
        "--no-arm",
        action="store_true",
        help="do not arm the guards at start: the robots stay stopped until fleet go",
    )
    live.add_argument(
        "--secure",
        action="store_true",
        help="mutual TLS and the router's access control on every link, with fresh keys in "
        "OUT/keys (docs/security.md)",
    )
    dryrun.add_dry_run(live)
    live.add_argument(
        "--engine",
        choices=ENGINES,
        default="kinematic",
        help="the sim's world: kinematic (the default) or pybullet (fleet-sim --engine)",
    )
    live.add_argument(
        "--agents-per-process",
        type=positive_int,
        default=1,
        metavar="K",
        help="simulation: run the agents K to a process, and the guards too (default 1, as on "
        "hardware; not with --secure)",
    )
    realtime.add_realtime_arg(live, "the agents' threads that answer frames")
    live.set_defaults(func=cmd_up)

    sub.add_parser(
        "record", help="record a live fleet into rerun (file, viewer or both)", fill=_record_args
    )

    view_p = sub.add_parser("view", help="open the rerun viewer on a recording")
    view_p.add_argument("recording", metavar="RUN.rrd")
    view_p.set_defaults(func=cmd_view)

    cmp = sub.add_parser("compare", help="overlay two runs (their --out directories) in a PNG")
    cmp.add_argument("run_a", metavar="RUN_A", help="a run directory (or its series.npz)")
    cmp.add_argument("run_b", metavar="RUN_B")
    cmp.add_argument("--out", metavar="FILE.png", required=True)
    cmp.add_argument("--label-a", metavar="TEXT", help="legend of RUN_A")
    cmp.add_argument("--label-b", metavar="TEXT", help="legend of RUN_B")
    cmp.set_defaults(func=cmd_compare)

    estop.add_parser(sub, "stop")
    estop.add_parser(sub, "go")
    status.add_parser(sub)
    check_rig.add_parser(sub)

    rtr = sub.add_parser(
        "router",
        help="run a Zenoh router alone (multi-machine setups)",
        description="A Zenoh router (mode router), listening on --listen (default "
        f"{DEFAULT_ROUTER}); with --tls DIR, the fleet's secured router of DIR/router.json5.",
    )
    dryrun.add_dry_run(rtr)
    add_zenoh_args(rtr, mode=False)
    rtr.set_defaults(func=cmd_router)

    _add_keys_parser(sub)
    _add_scenarios_parser(sub)

    bench = sub.add_parser("bench", help="benchmarks that print JSON figures")
    bench.add_argument(
        "what",
        choices=(
            "control",
            "transport",
            "record",
            "multihost",
            "timing",
            "qualisys",
            "soak",
            "faults",
            "estop",
            "sim",
            "groups",
        ),
        help="control: one agent's full step; transport: latency and scale of the live fleet; "
        "record: the recorder's CPU share and completeness with 7 agents at 50 Hz; "
        "multihost: a cut link's token loss, zero at the base and rejoin, agents in network "
        "namespaces (root); timing: agent start/stop and stale period, sim frame period, "
        "ticker; qualisys: reconnect, back-off and stop of the QTM source; soak: every "
        "process's RSS slope (MB/h) in a live run after a 1-minute warm-up; faults: kill -9 and "
        "SIGSTOP of random agents of a live 7-robot fleet, to a zero at the base, the robot "
        "still and the team re-formed; estop: a fleet-wide e-stop and an agent's kill -9 to "
        "every base's zero (python -m lab.bench.guard); sim: the real-time factor of the "
        "lockstep evaluation and of the world alone, 5, 7 and 24 robots (--engine); groups: the "
        "safety filter on every shipped scenario and --count random groups, order angular and "
        "listed, method hull and clearance: contacts, closest distances, stuck robots "
        "(in-process lockstep, not in CI)",
    )
    bench.add_argument(
        "--engine",
        choices=ENGINES,
        default="pybullet",
        help="sim: the world to time (default pybullet)",
    )
    bench.add_argument(
        "scenario",
        nargs="?",
        metavar="SCENARIO",
        help="soak: scenario file or deploy/scenarios name, stretched to the soak's length "
        "(default paper-test3: 7 robots at 50 Hz)",
    )
    bench.add_argument(
        "--minutes",
        type=positive_float,
        default=30.0,
        help="soak: minutes measured after the warm-up",
    )
    bench.add_argument(
        "--duration",
        type=float,
        default=20.0,
        help="transport, record: s of each live run; sim: simulated s of each team",
    )
    bench.add_argument(
        "--secure",
        action="store_true",
        help="transport: also with mutual TLS and the access control, side by side in the same "
        "run (the ping-pong as plain and as TLS clients of the router, each fleet up plain "
        "and --secure), with the ratios and the 1.3x p50 target",
    )
    bench.add_argument(
        "--cases",
        metavar="LIST",
        help="transport: the scaling cases instead, each after a ping-pong of its own: NxR "
        "(N agents at R Hz, hosted K = ceil(N/2) and then K = 1), NxRkK (that K), 1xR (one "
        "robot-agent against the ping-pong), comma-separated, or all (1x50 and 7, 20, 50 at 50 "
        "and 100 Hz; about 12 s + 2 x --duration a case: 25 min at the default 20 s)",
    )
    realtime.add_realtime_arg(bench, "transport --cases: the agents' frame-answering threads")
    bench.add_argument(
        "--iterations", type=int, default=3000, help="frames per case (each timed 3 times)"
    )
    bench.add_argument(
        "--repeats",
        type=positive_int,
        default=3,
        help="multihost, timing, qualisys: repetitions, of which the medians are printed",
    )
    bench.add_argument(
        "--trials",
        type=int,
        default=None,
        help="faults: kills and freezes, each (default 100); estop: e-stops and kills (default 20)",
    )
    bench.add_argument(
        "--reform-trials",
        type=int,
        default=5,
        metavar="R",
        help="faults: kills that also time the re-formation, 5-15 s each (default 5)",
    )
    bench.add_argument(
        "--stop-trials",
        type=int,
        default=30,
        metavar="S",
        help="faults: missed stops, a guard frozen during fleet stop (default 30)",
    )
    bench.add_argument(
        "--robots",
        type=int,
        default=None,
        help="faults: the team (default 7); estop: guards and fake agents (default 20)",
    )
    bench.add_argument(
        "--case",
        choices=("kill-freeze", "hung", "forged-frame-seq"),
        default="kill-freeze",
        help="faults: kill-freeze (kill -9 and SIGSTOP of agents, then --stop-trials missed "
        "stops; the default), hung (SIGSTOP of a guard under fleet up's watchdog to its base's "
        "zero) or forged-frame-seq (one command with a huge frame_seq, then the frames the robot "
        "lost); hung and forged: 3 robots, 30 trials by default",
    )
    bench.add_argument(
        "--guard-nice",
        type=int,
        metavar="N",
        help="faults, estop: start the guards at niceness N, as a systemd Nice= would (negative "
        "needs root; default: this process's)",
    )
    bench.add_argument(
        "--count",
        type=int,
        default=None,
        metavar="N",
        help="groups: random groups (default 200), besides the shipped scenarios",
    )
    bench.add_argument(
        "--seed", type=int, default=0, metavar="S", help="groups: the random groups' seed"
    )
    bench.add_argument(
        "--workers",
        type=int,
        choices=(1, 2),
        default=2,
        help="groups: worker processes (default 2, the most)",
    )
    bench.set_defaults(func=cmd_bench)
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


def cli(argv: Sequence[str] | None = None) -> int:
    """``fleet``: parse, run the subcommand; its exit status."""
    args = build_parser().parse_args(argv)
    setup_logging(_log_name(args.command))
    try:
        code: int = args.func(args)
    except ConfigError as err:
        print(f"fleet {args.command}: {err}", file=sys.stderr)
        return exits.USAGE
    except zenoh.ZError as err:
        print(f"fleet {args.command}: zenoh: {err}", file=sys.stderr)
        return exits.FAILURE
    except KeyboardInterrupt:
        return exits.INTERRUPTED
    return code


if __name__ == "__main__":
    sys.exit(cli())

"""The ``fleet`` command: ``fleet eval`` runs scenarios in lockstep, ``fleet bench`` measures."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import msgspec

from fleet import router as fleet_router
from fleet.argtypes import positive_float
from fleet.bench import bench_control
from fleet.bench_transport import bench_transport
from fleet.evaluate import evaluate
from fleet.metrics import Report
from fleet.paper import TABLE_II
from fleet.scenario import Scenario, ScenarioError, load_scenario
from fleet.up import up
from fleet.zsession import DEFAULT_FLEET, DEFAULT_ROUTER, add_zenoh_args

_COLUMNS = (
    ("scenario", 14, "{}"),
    ("method", 6, "{}"),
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
)


def format_row(report: Report) -> str:
    """One Table II-style row: ours, and the paper's published value beside it when known."""
    paper = TABLE_II.get((report.scenario, report.method))
    values = (
        report.scenario,
        report.method,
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
    )
    cells = (
        fmt.format(v).rjust(width) for (_, width, fmt), v in zip(_COLUMNS, values, strict=True)
    )
    return "  ".join(cells)


def format_header() -> str:
    return "  ".join(name.rjust(width) for name, width, _ in _COLUMNS)


def write_report(report: Report, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(msgspec.json.format(msgspec.json.encode(report), indent=2) + b"\n")


def _load_all(paths: Sequence[str], overrides: Sequence[str]) -> list[Scenario]:
    scenarios = [load_scenario(p, overrides) for p in paths]
    seen: dict[str, str] = {}
    for path, s in zip(paths, scenarios, strict=True):
        if s.name in seen:
            raise ScenarioError(path, "name", f"{s.name!r} is also the name of {seen[s.name]}")
        seen[s.name] = path
    return scenarios


def cmd_eval(args: argparse.Namespace) -> int:
    overrides = list(args.set)
    if args.method is not None:
        overrides.append(f"control.method={args.method}")
    scenarios = _load_all(args.scenarios, overrides)
    print(format_header(), flush=True)
    for s in scenarios:
        report = evaluate(s).report
        print(format_row(report), flush=True)
        if args.out is not None:
            out = Path(args.out) if len(scenarios) == 1 else Path(args.out) / s.name
            write_report(report, out / "report.json")
    return 0


def cmd_up(args: argparse.Namespace) -> int:
    return up(args.scenario, speed=args.speed, out=Path(args.out), listen=args.listen,
              fleet_name=args.fleet, restart=args.restart)  # fmt: skip


def cmd_bench(args: argparse.Namespace) -> int:
    if args.what == "transport":
        result = bench_transport(duration=args.duration)
    else:
        result = bench_control(iterations=args.iterations)
    print(json.dumps(result, indent=2))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fleet", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    ev = sub.add_parser("eval", help="run scenarios in lockstep and report Table II metrics")
    ev.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="scenario TOML files")
    ev.add_argument("--method", choices=("hull", "center"), help="override control.method")
    ev.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario value, e.g. --set control.kp=2 (repeatable)",
    )
    ev.add_argument(
        "--out", metavar="DIR", help="write DIR/report.json (DIR/<name>/report.json for several)"
    )
    ev.set_defaults(func=cmd_eval)

    live = sub.add_parser(
        "up", help="run a scenario live: router, sim, bridge, one agent per robot"
    )
    live.add_argument("scenario", metavar="SCENARIO", help="scenario TOML file")
    live.add_argument(
        "--speed", type=positive_float, default=1.0, help="times faster than real time"
    )
    live.add_argument("--out", metavar="DIR", default="out/up", help="where report.json goes")
    live.add_argument(
        "--listen", default=DEFAULT_ROUTER, metavar="ENDPOINT",
        help=f"where the router listens; outside clients connect here (default {DEFAULT_ROUTER})",
    )  # fmt: skip
    live.add_argument("--fleet", default=DEFAULT_FLEET, help="fleet name (key prefix fleet/NAME/)")
    live.add_argument(
        "--restart", choices=("never", "on-failure"), default="never",
        help="restart an agent that dies (after a short back-off)",
    )  # fmt: skip
    live.set_defaults(func=cmd_up)

    router = sub.add_parser("router", help="run a Zenoh router alone (multi-machine setups)")
    add_zenoh_args(router)
    router.set_defaults(func=fleet_router.main)

    bench = sub.add_parser("bench", help="benchmarks that print JSON figures")
    bench.add_argument(
        "what", choices=("control", "transport"),
        help="control: one agent's full step; transport: latency and scale of the live fleet",
    )  # fmt: skip
    bench.add_argument(
        "--duration", type=float, default=20.0, help="transport: seconds of each live run"
    )
    bench.add_argument(
        "--iterations", type=int, default=3000, help="frames per case (each timed 3 times)"
    )
    bench.set_defaults(func=cmd_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        code: int = args.func(args)
    except ScenarioError as err:
        print(f"fleet {args.command}: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    return code


if __name__ == "__main__":
    sys.exit(main())

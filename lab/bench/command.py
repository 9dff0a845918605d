"""``fleet bench WHAT``: each bench's flags checked (a bad one is exit 2, in one line), then
the bench run and its figures printed as JSON. Each bench imports what only it needs (numpy,
the sim, qtm-rt) when it is asked for."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Mapping

from fleet.node import exits, realtime

Figures = Mapping[str, object]
Outcome = Figures | int
"""A bench's figures, or the exit status of a refusal (its one line already printed)."""


def _refuse(what: str, line: str, code: int = exits.USAGE) -> int:
    print(f"fleet bench {what}: {line}", file=sys.stderr)
    return code


def _transport(args: argparse.Namespace) -> Outcome:
    from lab.bench.transport import bench_transport, parse_cases

    if args.cases is None:
        return bench_transport(duration=args.duration, secure=args.secure)
    try:
        cases = parse_cases(args.cases)
    except ValueError as err:
        return _refuse("transport", str(err))
    if (refused := realtime.refused(args.realtime)) is not None:
        return _refuse("transport", refused)
    return bench_transport(
        duration=args.duration, secure=args.secure, cases=cases, realtime=args.realtime
    )


def _record(args: argparse.Namespace) -> Outcome:
    from lab.bench.recorder import bench_record

    return bench_record(duration=args.duration)


def _multihost(args: argparse.Namespace) -> Outcome:
    from lab.bench.multihost import UnavailableError, bench_multihost

    try:
        return bench_multihost(repeats=args.repeats)
    except UnavailableError as err:
        return _refuse("multihost", str(err), exits.FAILURE)


def _timing(args: argparse.Namespace) -> Outcome:
    from lab.bench.timing import bench_timing

    return bench_timing(repeats=args.repeats)


def _qualisys(args: argparse.Namespace) -> Outcome:
    from lab.bench.qualisys import bench_qualisys

    return bench_qualisys(repeats=args.repeats)


def _soak(args: argparse.Namespace) -> Outcome:
    from lab.bench.soak import DEFAULT_SCENARIO, bench_soak

    try:
        return bench_soak(args.minutes, args.scenario or DEFAULT_SCENARIO)
    except (FileNotFoundError, ValueError) as err:
        return _refuse("soak", str(err))


def _forged(args: argparse.Namespace) -> Outcome:
    from lab.bench.faults import bench_forged

    trials = 30 if args.trials is None else args.trials
    robots = 3 if args.robots is None else args.robots
    if trials < 1 or robots < 3:
        return _refuse("faults", "--trials must be >= 1, --robots >= 3")
    return bench_forged(trials, robots)


def _hung(args: argparse.Namespace) -> Outcome:
    from lab.bench.faults import bench_hung

    trials = 30 if args.trials is None else args.trials
    robots = 3 if args.robots is None else args.robots
    if trials < 1 or robots < 1:
        return _refuse("faults --case hung", "--trials and --robots >= 1")
    return bench_hung(trials, robots, guard_nice=args.guard_nice)


def _kill_freeze(args: argparse.Namespace) -> Outcome:
    from lab.bench.faults import bench_faults

    trials = 100 if args.trials is None else args.trials
    if trials < 0 or args.reform_trials < 0 or args.stop_trials < 0:
        return _refuse("faults", "--trials, --reform-trials and --stop-trials must be >= 0")
    robots = 7 if args.robots is None else args.robots
    if robots < 3:
        return _refuse("faults", "--robots must be >= 3")
    return bench_faults(
        trials,
        args.reform_trials,
        robots,
        guard_nice=args.guard_nice,
        stop_trials=args.stop_trials,
    )


def _faults(args: argparse.Namespace) -> Outcome:
    cases = {"forged-frame-seq": _forged, "hung": _hung}
    return cases.get(args.case, _kill_freeze)(args)


def _sim(args: argparse.Namespace) -> Outcome:
    from lab.bench.sim import bench_sim

    return bench_sim(args.engine, duration=args.duration)


def _groups(args: argparse.Namespace) -> Outcome:
    from lab.bench.groups import bench_groups

    if args.count is not None and args.count < 0:
        return _refuse("groups", "--count must be >= 0")
    count = 200 if args.count is None else args.count
    return bench_groups(count=count, seed=args.seed, workers=args.workers)


def _estop(args: argparse.Namespace) -> Outcome:
    from lab.bench.guard import bench_guard

    trials = 20 if args.trials is None else args.trials
    robots = 20 if args.robots is None else args.robots
    if trials < 1 or robots < 1:
        return _refuse("estop", "--trials and --robots must be >= 1")
    return bench_guard(robots, trials, args.guard_nice)


def _control(args: argparse.Namespace) -> Outcome:
    from lab.bench.control import bench_control

    return bench_control(iterations=3000 if args.iterations is None else args.iterations)


def _tracker(args: argparse.Namespace) -> Outcome:
    from lab.bench.tracker import bench_tracker

    scans = 200 if args.iterations is None else args.iterations
    if scans < 1:
        return _refuse("tracker", "--iterations must be >= 1")
    return bench_tracker(scans=scans, seed=args.seed)


BENCHES: dict[str, Callable[[argparse.Namespace], Outcome]] = {
    "control": _control,
    "transport": _transport,
    "record": _record,
    "multihost": _multihost,
    "timing": _timing,
    "qualisys": _qualisys,
    "soak": _soak,
    "faults": _faults,
    "estop": _estop,
    "sim": _sim,
    "groups": _groups,
    "tracker": _tracker,
}
"""Each ``fleet bench WHAT``: ``--help``'s choices, in this order."""


def cmd_bench(args: argparse.Namespace) -> int:
    """``fleet bench``: run ``args.what``'s bench and print its figures as JSON; its status."""
    if args.realtime is not None and not (args.what == "transport" and args.cases is not None):
        print("fleet bench: --realtime is for transport --cases", file=sys.stderr)
        return exits.USAGE
    result = BENCHES[args.what](args)
    if isinstance(result, int):
        return result
    print(json.dumps(result, indent=2))
    return exits.OK

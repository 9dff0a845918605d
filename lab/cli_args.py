"""The flags of each ``fleet`` subcommand, one function each: :func:`lab.cli.build_parser` adds
a subcommand's flags when that subcommand is parsed, so each function imports what its flags
need (zenoh for ``--connect``, ...) only then; ``fleet --help`` needs none of them."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from fleet.node import realtime
from fleet.node.argtypes import positive_float, positive_int
from lab.bench.command import BENCHES

if TYPE_CHECKING:
    from lab.eval.evaluate import Engine

ENGINES: tuple[Engine, ...] = ("kinematic", "pybullet")
"""The worlds of ``--engine``: :data:`lab.eval.evaluate.ENGINES` (tests/test_core_cli.py holds
them equal), spelled here so that building the parser imports no numpy."""
RRD_NAME = "run.rrd"
""":data:`lab.live.up.RRD_NAME` (held equal the same way)."""


def eval_args(ev: argparse.ArgumentParser) -> None:
    """``fleet eval``."""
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


def up_args(live: argparse.ArgumentParser) -> None:
    """``fleet up``."""
    from fleet.node import dryrun
    from fleet.node.zsession import DEFAULT_ROUTER
    from fleet.wire.keys import DEFAULT_FLEET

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


def record_args(rec: argparse.ArgumentParser) -> None:
    """``fleet record``: its flags come from the recorder, which needs rerun (the [viz] extra)."""
    from fleet.node import dryrun
    from fleet.node.zsession import add_zenoh_args
    from lab.live import recorder

    recorder.add_args(rec)
    dryrun.add_dry_run(rec)
    add_zenoh_args(rec)


def view_args(view_p: argparse.ArgumentParser) -> None:
    """``fleet view``."""
    view_p.add_argument("recording", metavar="RUN.rrd")


def compare_args(cmp: argparse.ArgumentParser) -> None:
    """``fleet compare``."""
    cmp.add_argument("run_a", metavar="RUN_A", help="a run directory (or its series.npz)")
    cmp.add_argument("run_b", metavar="RUN_B")
    cmp.add_argument("--out", metavar="FILE.png", required=True)
    cmp.add_argument("--label-a", metavar="TEXT", help="legend of RUN_A")
    cmp.add_argument("--label-b", metavar="TEXT", help="legend of RUN_B")


def stop_args(p: argparse.ArgumentParser) -> None:
    """``fleet stop`` (:mod:`lab.live.estop`)."""
    from lab.live import estop

    estop.add_args(p, "stop")


def go_args(p: argparse.ArgumentParser) -> None:
    """``fleet go`` (:mod:`lab.live.estop`)."""
    from lab.live import estop

    estop.add_args(p, "go")


def status_args(p: argparse.ArgumentParser) -> None:
    """``fleet status`` (:mod:`lab.live.status`)."""
    from lab.live import status

    status.add_args(p)


def check_rig_args(p: argparse.ArgumentParser) -> None:
    """``fleet check-rig`` (:mod:`lab.live.check_rig`)."""
    from lab.live import check_rig

    check_rig.add_args(p)


def router_args(rtr: argparse.ArgumentParser) -> None:
    """``fleet router``."""
    from fleet.node import dryrun
    from fleet.node.zsession import DEFAULT_ROUTER, add_zenoh_args

    rtr.description = (
        "A Zenoh router (mode router), listening on --listen (default "
        f"{DEFAULT_ROUTER}); with --tls DIR, the fleet's secured router of DIR/router.json5."
    )
    dryrun.add_dry_run(rtr)
    add_zenoh_args(rtr, mode=False)


def keys_args(keys_p: argparse.ArgumentParser) -> None:
    """``fleet keys init`` and ``fleet keys add``."""
    from fleet.wire.keys import DEFAULT_FLEET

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


def scenarios_args(scen: argparse.ArgumentParser) -> None:
    """``fleet scenarios random``."""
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


def bench_args(bench: argparse.ArgumentParser) -> None:
    """``fleet bench``: one set of flags for every bench; each says which benches read it."""
    bench.add_argument(
        "what",
        choices=tuple(BENCHES),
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
        "(in-process lockstep, not in CI); tracker: a robot's LiDAR sweep and its tracker's "
        "step (detect and track) per scan, 5 and 20 walking persons, 360 beams",
    )
    _bench_run_args(bench)
    _bench_fault_args(bench)
    _bench_group_args(bench)


def _bench_run_args(bench: argparse.ArgumentParser) -> None:
    """How long and how often: the world, the soak, the live runs, the repeats."""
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
        "--iterations",
        type=int,
        default=None,
        help="control: frames per case, each timed 3 times (default 3000); tracker: scans per "
        "robot per case (default 200)",
    )
    bench.add_argument(
        "--repeats",
        type=positive_int,
        default=3,
        help="multihost, timing, qualisys: repetitions, of which the medians are printed",
    )


def _bench_fault_args(bench: argparse.ArgumentParser) -> None:
    """``faults`` and ``estop``: trials, the team, the case, the guards' niceness."""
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


def _bench_group_args(bench: argparse.ArgumentParser) -> None:
    """``groups``: how many random groups, their seed, the worker processes."""
    bench.add_argument(
        "--count",
        type=int,
        default=None,
        metavar="N",
        help="groups: random groups (default 200), besides the shipped scenarios",
    )
    bench.add_argument(
        "--seed",
        type=int,
        default=0,
        metavar="S",
        help="groups: the random groups' seed; tracker: the scene's and the noise's",
    )
    bench.add_argument(
        "--workers",
        type=int,
        choices=(1, 2),
        default=2,
        help="groups: worker processes (default 2, the most)",
    )

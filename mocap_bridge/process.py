"""``mocap-bridge``: the one place poses enter the fleet.

Every frame a :class:`~mocap_bridge.source.Source` produces is published on
``fleet/{fleet}/mocap/frame`` with the same ``seq``, ``stamp`` and bodies and a fresh ``sent``
(wall clock at publication), straight from the source's callback: no queue, no extra thread.

Sources (``--source NAME [ARG]``): ``sim`` (the simulator's truth), ``replay FILE`` (a recorded
session), ``motioncapture TYPE --rig FILE`` (libmotioncapture) and ``qualisys HOST[:PORT] --rig
FILE`` (QTM's real-time server through qtm-rt, port 22223 by default; it reconnects by itself).
Without ``--source``, a rig file's ``[source]`` table names the source (``--mocap-option``
flags over its ``options``), else it is ``sim``. ``--team FILE`` checks that the rig has a
robot body for every robot of the fleet file (and the one its ``body`` names) before streaming.

Exit status: 0 on SIGINT/SIGTERM, 1 when the Zenoh session cannot be opened, 2 for bad flags.
"""

from __future__ import annotations

import argparse
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import msgspec
import zenoh

from fleet.config.loader import ConfigError, load_team
from fleet.config.rig import Rig, load_rig, team_problem
from fleet.wire import keys
from fleet.wire.argtypes import positive_float
from fleet.wire.messages import ENCODING, Frame, encode
from fleet.wire.runtime import StopFlag, say
from fleet.wire.zsession import add_zenoh_args, config_from_args, wait_for_subscriber
from mocap_bridge.motioncapture_source import MotionCaptureSource
from mocap_bridge.qualisys_source import QualisysError, QualisysSource, parse_address
from mocap_bridge.replay_source import ReplayError, ReplaySource
from mocap_bridge.sim_source import SimSource
from mocap_bridge.source import Source

NAME = "mocap-bridge"

EXIT_OK = 0
EXIT_ZENOH = 1
EXIT_USAGE = 2


@dataclass(frozen=True)
class SourceOptions:
    """What ``--source NAME [ARG]`` and the source flags say, for the source factories."""

    arg: str | None = None  # replay's FILE, motioncapture's TYPE, qualisys's HOST[:PORT]
    replay_speed: float = 1.0
    rig: Rig | None = None  # ``--rig FILE``, loaded
    mocap_options: tuple[tuple[str, str], ...] = ()  # ``--mocap-option KEY=VALUE``


SourceFactory = Callable[[zenoh.Session, str, SourceOptions], Source]


def _log(message: str) -> None:
    say(NAME, message)


def _sim_source(session: zenoh.Session, fleet: str, options: SourceOptions) -> Source:
    return SimSource(session, fleet, log=_log)


def _replay_source(session: zenoh.Session, fleet: str, options: SourceOptions) -> Source:
    if options.arg is None:
        raise ReplayError("--source replay needs a FILE (.rrd or .csv)")
    source = ReplaySource.of(Path(options.arg), options.replay_speed)
    _log(f"replaying {len(source.frames)} frames of {options.arg} at x{options.replay_speed:g}")
    return source


def _motioncapture_source(session: zenoh.Session, fleet: str, options: SourceOptions) -> Source:
    if options.arg is None or options.rig is None:
        raise ReplayError(
            "--source motioncapture needs a TYPE (vicon, optitrack, qualisys, "
            "vrpn, mock, ...) and --rig FILE"
        )
    rig = options.rig
    source = MotionCaptureSource(options.arg, dict(options.mocap_options), rig, log=_log)
    _log(f"motioncapture {options.arg!r}: {len(rig.bodies)} bodies of rig {rig.name!r}")
    return source


def _qualisys_source(session: zenoh.Session, fleet: str, options: SourceOptions) -> Source:
    if options.arg is None or options.rig is None:
        raise QualisysError(
            "--source qualisys needs a HOST[:PORT] (the QTM computer) and --rig FILE"
        )
    host, port = parse_address(options.arg)
    rig = options.rig
    source = QualisysSource(host, port, rig, log=_log, options=dict(options.mocap_options))
    _log(
        f"qualisys {host}:{port} ({source.frames_arg}): {len(rig.bodies)} bodies of rig "
        f"{rig.name!r}, {rig.rate:g} Hz +- {100 * rig.rate_tolerance:g} %"
    )
    return source


SOURCES: dict[str, SourceFactory] = {
    "sim": _sim_source,
    "replay": _replay_source,
    "motioncapture": _motioncapture_source,
    "qualisys": _qualisys_source,
}
"""Source name (``--source``) -> how to build it from the bridge's session, fleet, options."""


_SUBSCRIBER_WAIT = 5.0  # s a replay waits for its first subscriber before frame 0


class Forwarder:
    """The frame callback: republish each frame with ``sent`` set to now."""

    def __init__(self, publisher: zenoh.Publisher) -> None:
        self._publisher = publisher
        self._lock = threading.Lock()
        self.forwarded = 0

    def __call__(self, frame: Frame) -> None:
        out = msgspec.structs.replace(frame, sent=time.time())
        self._publisher.put(encode(out))
        with self._lock:
            self.forwarded += 1


def main(
    config: zenoh.Config,
    fleet: str,
    *,
    source: str = "sim",
    options: SourceOptions | None = None,
    stop: StopFlag | None = None,
) -> int:
    """Bridge frames from the named source until stopped (or, for a replay, until its last
    frame is out); the process's exit status."""
    make_source = SOURCES.get(source)
    if make_source is None:
        raise ValueError(f"unknown source {source!r}, expected one of {', '.join(SOURCES)}")
    options = options if options is not None else SourceOptions()
    if stop is None:
        stop = StopFlag()
    try:
        session = zenoh.open(config)
    except zenoh.ZError as err:
        _log(f"cannot open the zenoh session: {err}")
        return EXIT_ZENOH
    with (
        session,
        session.declare_publisher(keys.frame(fleet), encoding=zenoh.Encoding(ENCODING)) as pub,
        make_source(session, fleet, options) as frames,  # closed first: no forwarding after
    ):
        forwarder = Forwarder(pub)
        replay = isinstance(frames, ReplaySource)  # a recording has no second chance
        if replay and not wait_for_subscriber(pub, _SUBSCRIBER_WAIT, stop) and not stop.is_set():
            _log(f"nobody subscribes after {_SUBSCRIBER_WAIT:g} s: replaying anyway")
        frames.start(forwarder)
        _log(f"forwarding frames from source {frames.name!r} to {keys.frame(fleet)}")
        while not stop.wait(0.1):
            if isinstance(frames, ReplaySource) and frames.finished:
                break
    _log(f"forwarded {forwarder.forwarded} frames, dropped {frames.dropped} malformed")
    return EXIT_OK


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=NAME,
        description="Motion-capture bridge: publishes every frame of a source on "
        "fleet/NAME/mocap/frame.",
    )
    p.add_argument(
        "--source",
        nargs="+",
        metavar=("NAME", "FILE"),
        help="where frames come from (default: the rig file's [source], else sim): sim (the "
        "simulator's fleet/NAME/sim/truth), "
        "replay FILE (a .rrd recording or a stamp,id,kind,x,y,yaw CSV), motioncapture TYPE "
        "(libmotioncapture: vicon, optitrack, qualisys, vrpn, mock, ...; needs --rig), or "
        "qualisys HOST[:PORT] (QTM's real-time server through qtm-rt, port 22223 by default; "
        "needs --rig; reconnects by itself)",
    )
    p.add_argument(
        "--rig", metavar="FILE", help="rig file: mocap bodies, transform, rate, and the source"
    )
    p.add_argument(
        "--team",
        metavar="FILE",
        help="fleet file to check the rig against: exit 2 unless every robot has its body",
    )
    p.add_argument(
        "--mocap-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an option of the motioncapture connection, e.g. hostname=192.168.1.5, or of "
        "qualisys: frames=allframes (default), frequency:N or frequencydivisor:N (repeatable)",
    )
    p.add_argument(
        "--replay-speed",
        type=positive_float,
        default=1.0,
        metavar="K",
        help="replay K times faster than recorded (default: 1)",
    )
    add_zenoh_args(p)
    return p


def cli(argv: Sequence[str] | None = None) -> int:
    stop = StopFlag()  # first, so that Ctrl-C while starting is a clean stop too
    args = parser().parse_args(argv)
    try:
        rig = load_rig(args.rig) if args.rig is not None else None
        if args.team is not None:
            if rig is None:
                raise ConfigError(args.team, None, "--team needs a --rig to check")
            team = load_team(args.team)
            problem = team_problem(rig, [(r.id, r.body) for r in team.robots])
            if problem is not None:
                raise ConfigError(args.team, None, problem)
    except ConfigError as err:
        _log(str(err))
        return EXIT_USAGE
    from_rig = rig.source if rig is not None and args.source is None else None
    name: str
    rest: list[str]
    if from_rig is not None:
        name, rest = from_rig.kind, [from_rig.arg]
    else:
        name, *rest = args.source or ["sim"]
    if name not in SOURCES or len(rest) > 1 or (name == "sim" and rest):
        _log(
            f"--source: expected sim, replay FILE, motioncapture TYPE or qualisys HOST[:PORT], "
            f"got {' '.join([name, *rest])}"
        )
        return EXIT_USAGE
    pairs = [o.partition("=") for o in args.mocap_option]
    if any(not sep or not key for key, sep, _ in pairs):
        _log(f"--mocap-option: expected KEY=VALUE, got {args.mocap_option}")
        return EXIT_USAGE
    try:
        config = config_from_args(args)
    except zenoh.ZError as err:
        _log(f"bad zenoh configuration: {err}")
        return EXIT_USAGE
    mocap_options = dict(from_rig.options) if from_rig is not None else {}
    mocap_options.update((k, v) for k, _, v in pairs)  # the flags over the rig file
    options = SourceOptions(
        arg=rest[0] if rest else None,
        replay_speed=args.replay_speed,
        rig=rig,
        mocap_options=tuple(mocap_options.items()),
    )
    try:
        return main(config, args.fleet, source=name, options=options, stop=stop)
    except (ReplayError, ConfigError, QualisysError) as err:
        _log(str(err))
        return EXIT_USAGE
    except RuntimeError as err:  # libmotioncapture: unknown type, unreachable system
        _log(f"motioncapture: {err}")
        return EXIT_USAGE

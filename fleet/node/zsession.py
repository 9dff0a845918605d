"""The one way every process configures its Zenoh session: shared flags, one builder.

Flags (as zenoh-python's examples/common.py): ``--mode``, ``--connect``, ``--listen``,
``--config FILE`` (JSON5), ``--no-multicast-scouting``, ``--lease S`` (how soon a lost link is
noticed), the fleet's ``--fleet NAME`` and ``--tls DIR``.

The details are in docs/protocol.md, "`fleet/node/zsession.py`".
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import zenoh

from fleet.node.argtypes import parsed
from fleet.node.loop import StopFlag
from fleet.security.names import tls_endpoint
from fleet.wire.keys import DEFAULT_FLEET, check_name

if TYPE_CHECKING:
    from fleet.config.schema import Team
    from fleet.security.member import MemberFiles

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"


def add_zenoh_args(parser: argparse.ArgumentParser, *, mode: bool = True) -> None:
    """The shared flags; ``mode`` False for a command whose mode is fixed (``fleet router``)."""
    group = parser.add_argument_group("zenoh")
    if mode:
        group.add_argument(
            "--mode",
            choices=("peer", "client", "router"),
            help="zenoh session mode (default: peer; client with --tls)",
        )
    else:
        parser.set_defaults(mode=None)
    group.add_argument(
        "--connect",
        "-e",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    group.add_argument(
        "--listen",
        "-l",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to listen on (repeatable)",
    )
    group.add_argument("--config", metavar="FILE", help="zenoh JSON5 configuration file")
    group.add_argument(
        "--no-multicast-scouting", action="store_true", help="disable multicast scouting"
    )
    group.add_argument(
        "--lease",
        type=_lease,
        metavar="S",
        help="seconds without a message before a link counts as lost: the router then drops "
        "this process and its liveliness token (default: zenoh's 10 s; keep-alives go 4 times "
        "per lease)",
    )
    group.add_argument(
        "--fleet",
        type=_fleet_name,
        help="fleet name, the key prefix fleet/NAME/ (default: the fleet file's name, else "
        f"{DEFAULT_FLEET})",
    )
    group.add_argument(
        "--tls",
        metavar="DIR",
        help="join the fleet's secured router as a client over tls/ with this process's own "
        "certificate from DIR (made by fleet keys init; default: the fleet file's "
        "[security] dir, else none)",
    )


def _fleet_name(text: str) -> str:
    try:
        return check_name("fleet name", text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _lease(text: str) -> float:
    value = parsed(text, float, "seconds")
    if not MIN_LEASE <= value <= MAX_LEASE:
        raise argparse.ArgumentTypeError(f"must be in [{MIN_LEASE:g}, {MAX_LEASE:g}] s, got {text}")
    return value


MIN_LEASE = 0.1  # s: keep-alives every 25 ms, already a load at 50 Hz links
MAX_LEASE = 3600.0  # s


def zenoh_config(
    *,
    mode: str | None = None,
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    config_file: str | None = None,
    multicast_scouting: bool = True,
    lease: float | None = None,
    tls: MemberFiles | None = None,
) -> zenoh.Config:
    """A zenoh.Config from the shared flags (the file first, then the flags on top).

    ``lease`` (s) is the link lease this process announces: a peer or router that hears
    nothing from it for that long closes the link, and its liveliness tokens go with it.
    Zenoh sends a keep-alive every lease / 4 on an idle link.

    With ``tls``, a client of the secured router: ``connect`` on ``tls/`` (``tcp/`` becomes
    ``tls/``), mutual TLS with these files, no scouting; another ``mode``, a ``listen``
    endpoint or another protocol is a ValueError.
    """
    if tls is not None:
        if mode not in (None, "client"):
            raise ValueError(
                f"--tls: a process under access control is a client of the router, not a {mode}"
            )
        if listen:
            raise ValueError("--tls: a client of the secured router listens on nothing")
        mode, connect, multicast_scouting = "client", [tls_endpoint(e) for e in connect], False
    # annotated: the stubs' Self is Any before Python 3.11
    config: zenoh.Config = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    if mode is not None:
        config.insert_json5("mode", json.dumps(mode))
    if connect:
        config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen:
        config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if not multicast_scouting:
        config.insert_json5("scouting/multicast/enabled", "false")
    if lease is not None:
        config.insert_json5("transport/link/tx/lease", json.dumps(round(lease * 1000)))
    if tls is not None:
        for name, value in (
            ("root_ca_certificate", str(tls.ca)),
            ("connect_certificate", str(tls.certificate)),
            ("connect_private_key", str(tls.private_key)),
            ("enable_mtls", True),  # or the client sends no certificate
        ):
            config.insert_json5(f"transport/link/tls/{name}", json.dumps(value))
    return config


def tls_dir(args: argparse.Namespace, team: Team | None = None) -> Path | None:
    """The key directory of ``args`` (``--tls``), else of the fleet file (``[security] dir``)."""
    if getattr(args, "tls", None):
        return Path(args.tls)
    if team is not None and team.security_dir is not None:
        return Path(team.security_dir)
    return None


def secure_files(directory: Path, member: str, team: Team | None = None) -> MemberFiles:
    """Member ``member``'s checked files in ``directory`` (ValueError, one line, if unusable);
    with ``team``, a certificate of someone outside its fleet is refused too."""
    from fleet.security import names
    from fleet.security.member import KeyFileError, member_files  # cryptography: only here

    members = names.members(team.ids) if team is not None else None
    try:
        return member_files(directory, member, members=members)
    except KeyFileError as err:
        raise ValueError(str(err)) from None


def secure_endpoint(directory: Path) -> str:
    """Where a secured process connects when told nowhere: the router ``fleet keys init`` was
    given (``DIR/keys.json``, on the operator's machine), else this machine's router on tls/."""
    try:
        meta = json.loads((directory / "keys.json").read_text())
        return str(meta["listen"])
    except (OSError, ValueError, KeyError, TypeError):
        return tls_endpoint(DEFAULT_ROUTER)


def resolve_fleet(args: argparse.Namespace, team: Team | None = None) -> str:
    """The fleet a process joins, set on ``args.fleet``: ``--fleet``, else the name of the
    fleet file of ``team`` (a scenario has none), else :data:`DEFAULT_FLEET`. ValueError (one
    line) when the file's name cannot be a fleet name."""
    given = getattr(args, "fleet", None)
    if given is None:
        named = team.fleet if team is not None else None
        if named is None:
            given = DEFAULT_FLEET
        else:
            try:
                given = check_name("fleet name", named)
            except ValueError as err:
                raise ValueError(f"the fleet file's name: {err}; give --fleet NAME") from None
    args.fleet = given
    return given


def config_from_args(
    args: argparse.Namespace, member: str | None = None, team: Team | None = None
) -> zenoh.Config:
    """The Zenoh config of the shared flags; with a key directory (:func:`tls_dir`), that of
    member ``member`` (its common name; None: this command cannot join a secured fleet) of the
    fleet of ``team``. Also sets ``args.fleet`` (:func:`resolve_fleet`). ValueError (one line)
    for flags or key files that cannot be used."""
    resolve_fleet(args, team)
    directory = tls_dir(args, team)
    tls = None
    connect = list(args.connect)
    if directory is not None:
        if member is None:
            raise ValueError("--tls: this command cannot join a secured fleet")
        tls = secure_files(directory, member, team)
        connect = connect or [secure_endpoint(directory)]
    return zenoh_config(
        mode=args.mode,
        connect=connect,
        listen=args.listen,
        config_file=args.config,
        multicast_scouting=not args.no_multicast_scouting,
        lease=args.lease,
        tls=tls,
    )


def operator_config(
    args: argparse.Namespace, member: str | None, team: Team | None = None
) -> zenoh.Config:
    """The Zenoh config of an operator's tool (``fleet stop``, ``go``, ``status``, ``record``):
    it reaches the fleet it is pointed at and no other.

    Without ``--connect`` or ``--config``, it connects to the fleet file's ``router``, else to
    the secured router of its key files (``--tls``, ``[security] dir``), else to
    :data:`DEFAULT_ROUTER` (a ``fleet up`` on this machine). Without ``--mode`` or
    ``--config``, it is a client with no multicast scouting: a peer that scouts by multicast
    would find, and stop or arm, another fleet on the network when its router is not there.
    An explicit ``--mode`` or ``--config`` is kept as given. Sets ``args.connect``, ``mode``,
    ``no_multicast_scouting`` and ``fleet`` to what it chose; ValueError (one line) as
    :func:`config_from_args`."""
    secured = tls_dir(args, team) is not None
    if not args.connect and args.config is None:
        if team is not None and team.router is not None:
            args.connect = [team.router]
        elif not secured:
            args.connect = [DEFAULT_ROUTER]
    if args.mode is None and args.config is None:
        args.mode = "client"
        args.no_multicast_scouting = True
    return config_from_args(args, member, team)


def child_args(endpoint: str, fleet: str) -> list[str]:
    """Flags ``fleet up`` gives each child: a peer that joins through the router, no scouting.

    Each peer also listens on an ephemeral loopback port, and the router's gossip tells the
    peers of each other, so frames and commands go peer to peer (one link) instead of through
    the router (two links): measured 1.19 ms against 2.14 ms median round trip at 50 Hz on
    the 2-core development VM. The router still carries everything to outside clients.
    """
    return [
        "--mode",
        "peer",
        "--connect",
        endpoint,
        "--listen",
        "tcp/127.0.0.1:0",
        "--no-multicast-scouting",
        "--fleet",
        fleet,
    ]


def matching(publisher: zenoh.Publisher) -> bool:
    """Whether some subscriber matches the publisher (the stubs type this as bool)."""
    return bool(publisher.matching_status.matching)  # type: ignore[attr-defined]


def wait_for_subscriber(publisher: zenoh.Publisher, timeout: float, stop: StopFlag) -> bool:
    """Wait up to ``timeout`` s (or until ``stop``) for a subscriber to match ``publisher``:
    a sample published before its subscribers' declarations arrived would be lost to them.
    True once one matches."""
    deadline = time.monotonic() + timeout
    while not matching(publisher):
        remaining = deadline - time.monotonic()
        if remaining <= 0.0 or stop.wait(min(0.02, remaining)):
            return False
    return True


ROUTER_WAIT = 30.0  # s a client waits for its router at start-up before it gives up
RETRY_FIRST, RETRY_MAX = 0.25, 2.0  # s between attempts: doubling from the first to the most
QUICK = (0.1, 0.1)  # s: a router just started by the caller (fleet up, the benches, the tests)


def open_session(
    config: zenoh.Config,
    stop: StopFlag | None = None,
    *,
    wait: float = ROUTER_WAIT,
    log: Callable[[str], None] | None = None,
    pauses: tuple[float, float] = (RETRY_FIRST, RETRY_MAX),
    still: Callable[[], None] | None = None,
) -> zenoh.Session:
    """``zenoh.open(config)``, retried while the router is not up yet, as a peer does.

    A client (every ``--tls`` process, or ``--mode client``) fails at once when nothing answers
    at its ``connect`` endpoints; a peer opens and connects later. This tries again every
    0.25 s, then 0.5, 1, 2 s, for up to ``wait`` s; then the last ``zenoh.ZError`` is raised.
    ``log`` hears one line when the first attempt fails. Each attempt returns at once (a
    refused connection), and the waits between them are ``stop``'s: SIGINT or SIGTERM (a
    ``StopFlag``) or Ctrl-C (without one) ends the wait with KeyboardInterrupt. ``pauses``: the
    first and the longest wait between attempts (the benches and tests retry every 0.1 s);
    ``still``, called after each failed attempt, may raise to give up at once (``fleet up``:
    its router exited)."""
    deadline = time.monotonic() + wait
    first, most = pauses
    pause = first
    while True:
        try:
            return zenoh.open(config)
        except zenoh.ZError:
            if still is not None:
                still()
            left = deadline - time.monotonic()
            if left <= 0.0:
                raise
            if log is not None and pause == first:
                where = ", ".join(json.loads(config.get_json("connect/endpoints")) or ["-"])
                log(f"no router answers at {where} yet: trying again for up to {wait:g} s")
            nap = min(pause, left)
            if stop is not None:
                if stop.wait(nap):
                    raise KeyboardInterrupt from None
            else:
                time.sleep(nap)  # Ctrl-C raises KeyboardInterrupt here
            pause = min(2.0 * pause, most)

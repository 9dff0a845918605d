"""The key directory ``fleet keys init`` writes and ``fleet keys add`` extends (an interface):
the fleet's CA, each member's certificate and key, the secured router's ``router.json5`` and
``keys.json``, file by file in docs/security.md, "`fleet/security/keydir.py`".

Generation is in :mod:`.certs` and :mod:`.acl`; this module only lays the files out.
"""

from __future__ import annotations

import datetime as dt
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fleet.config.loader import load_team
from fleet.config.schema import Team
from fleet.security import acl, certs, names
from fleet.wire import keys

CA_CERT = "ca.pem"
CA_KEY = "ca.key"
ROUTER_CONFIG = "router.json5"
META = "keys.json"
KEY_MODE = 0o600
CERT_MODE = 0o644
DIR_MODE = 0o700
LOOPBACK_HOSTS = ("localhost", "127.0.0.1")


class KeyDirError(Exception):
    """A key directory that cannot be written or extended as asked (one line)."""


def cert_path(directory: Path, cn: str) -> Path:
    return directory / f"{cn}.pem"


def key_path(directory: Path, cn: str) -> Path:
    return directory / f"{cn}.key"


def _write(path: Path, data: bytes, mode: int) -> None:
    """Write ``data`` to ``path`` with ``mode``, never readable by others in between."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    try:
        os.fchmod(fd, mode)
        os.write(fd, data)
    finally:
        os.close(fd)


def _write_member(directory: Path, issued: certs.Issued, cn: str) -> None:
    _write(key_path(directory, cn), issued.key_pem, KEY_MODE)
    _write(cert_path(directory, cn), issued.cert_pem, CERT_MODE)


def _host_of(endpoint: str) -> str:
    """The host of ``PROTO/HOST:PORT`` (``[v6]`` brackets removed)."""
    address = endpoint.partition("/")[2].partition("#")[0]
    host = address.rpartition(":")[0] or address
    return host.strip("[]")


def _router_hosts(listen: str) -> tuple[str, ...]:
    host = _host_of(listen)
    extra = () if host in ("", "0.0.0.0", "::") else (host,)
    return (*extra, *LOOPBACK_HOSTS)


def _write_router_config(
    directory: Path, team: Team, fleet: str, listen: str, robots: Sequence[str]
) -> None:
    root = directory.resolve()
    tls = acl.TlsFiles(
        str(root / CA_CERT), str(cert_path(root, names.ROUTER)), str(key_path(root, names.ROUTER))
    )
    config = acl.router_config(team, fleet, listen, tls, robots)
    _write(directory / ROUTER_CONFIG, (json.dumps(config, indent=2) + "\n").encode(), CERT_MODE)


def _write_meta(
    directory: Path, team_file: str, fleet: str, listen: str, robots: Sequence[str]
) -> None:
    meta = {"team": team_file, "fleet": fleet, "listen": listen, "robots": list(robots)}
    _write(directory / META, (json.dumps(meta, indent=2) + "\n").encode(), CERT_MODE)


def listen_endpoint(team: Team, listen: str | None) -> str:
    """The router's ``tls/`` endpoint: ``listen`` if given, else the fleet file's router on
    ``tls/``, else ``tls/127.0.0.1:7447``."""
    chosen = listen or team.router or "tcp/127.0.0.1:7447"
    try:
        return names.tls_endpoint(chosen)
    except ValueError as err:
        raise KeyDirError(f"router endpoint: {err}") from None


def init(
    directory: Path,
    team_file: str | os.PathLike[str],
    *,
    fleet: str | None = None,
    listen: str | None = None,
    force: bool = False,
    days: int = certs.DEFAULT_DAYS,
    now: dt.datetime | None = None,
) -> list[Path]:
    """Write a fresh CA, every member's key and certificate and ``router.json5`` into
    ``directory``; the files written. An existing non-empty directory is refused unless
    ``force`` (then the files of the layout are overwritten; others are left). ``fleet``: the
    fleet name the rules cover; None, the fleet file's name (what its processes join, unless
    given ``--fleet``), else ``default`` for a scenario."""
    team = load_team(team_file)
    fleet = fleet if fleet is not None else team.fleet or keys.DEFAULT_FLEET
    try:
        keys.check_name("fleet name", fleet)
    except ValueError as err:
        raise KeyDirError(str(err)) from None
    endpoint = listen_endpoint(team, listen)
    if directory.exists() and not directory.is_dir():
        raise KeyDirError(f"{directory} exists and is not a directory")
    if directory.is_dir() and any(directory.iterdir()) and not force:
        raise KeyDirError(f"{directory} exists and is not empty (give --force to overwrite it)")
    directory.mkdir(mode=DIR_MODE, parents=True, exist_ok=True)
    os.chmod(directory, DIR_MODE)
    when = now or dt.datetime.now(dt.timezone.utc)
    ca = certs.new_ca(fleet, when, days)
    _write(directory / CA_KEY, ca.key_pem, KEY_MODE)
    _write(directory / CA_CERT, ca.cert_pem, CERT_MODE)
    for cn in names.members(team.ids):
        hosts = _router_hosts(endpoint) if cn == names.ROUTER else ()
        _write_member(directory, certs.issue(ca, cn, when, days, hosts), cn)
    _write_router_config(directory, team, fleet, endpoint, team.ids)
    _write_meta(directory, os.path.abspath(team_file), fleet, endpoint, team.ids)
    return sorted(directory.iterdir())


def _read_meta(directory: Path) -> dict[str, Any]:
    try:
        meta: dict[str, Any] = json.loads((directory / META).read_text())
    except FileNotFoundError:
        raise KeyDirError(f"{directory / META} is missing (not made by fleet keys init?)") from None
    except (OSError, ValueError) as err:
        raise KeyDirError(f"{directory / META}: {err}") from None
    return meta


def add(
    directory: Path,
    robot: str,
    *,
    team_file: str | os.PathLike[str] | None = None,
    days: int = certs.DEFAULT_DAYS,
    now: dt.datetime | None = None,
) -> list[Path]:
    """Add robot ``robot``'s agent and guard to ``directory`` (signed by its ``ca.key``) and
    write ``router.json5`` again with it; the files written. The robot must be in the fleet
    file (``team_file``, default the one ``init`` was given) and not yet have keys."""
    if not directory.is_dir():
        raise KeyDirError(f"{directory} is not a key directory (run fleet keys init first)")
    for name in (CA_KEY, CA_CERT):
        if not (directory / name).is_file():
            raise KeyDirError(f"{directory / name} is missing: keys add must run where the CA is")
    meta = _read_meta(directory)
    source = team_file if team_file is not None else str(meta["team"])
    team = load_team(source)
    if robot not in team.ids:
        raise KeyDirError(f"robot {robot!r} is not in {source} (add it to the fleet file first)")
    for cn in (names.agent(robot), names.guard(robot)):
        if cert_path(directory, cn).exists() or key_path(directory, cn).exists():
            raise KeyDirError(f"{cn} already has keys in {directory}")
    ca = certs.Issued((directory / CA_KEY).read_bytes(), (directory / CA_CERT).read_bytes())
    when = now or dt.datetime.now(dt.timezone.utc)
    written: list[Path] = []
    for cn in (names.agent(robot), names.guard(robot)):
        _write_member(directory, certs.issue(ca, cn, when, days), cn)
        written += [key_path(directory, cn), cert_path(directory, cn)]
    robots = [r for r in team.ids if r in {*meta["robots"], robot}]
    fleet, endpoint = str(meta["fleet"]), str(meta["listen"])
    _write_router_config(directory, team, fleet, endpoint, robots)
    _write_meta(directory, os.path.abspath(source), fleet, endpoint, robots)
    return [*written, directory / ROUTER_CONFIG, directory / META]

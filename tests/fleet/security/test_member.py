"""``member_files``: a member's key files checked before its process joins the secured router,
each unusable file refused with one line naming it and what is wrong; the same line (exit 2)
from a process's command line before it opens any session."""

from __future__ import annotations

import datetime as dt
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from cryptography import x509

from fleet.security import certs, keydir, names
from fleet.security.keydir import CA_CERT, CA_KEY, ROUTER_CONFIG, cert_path, key_path
from fleet.security.member import KeyFileError, MemberFiles, member_files

ROOT = Path(__file__).parents[3]
PAIR = ROOT / "deploy" / "scenarios" / "pair.toml"  # robots r1..r4
FLEET = "sec"
CN = "agent-r1"
MEMBERS = names.members(("r1", "r2", "r3", "r4"))


@pytest.fixture(scope="module")
def pristine(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One key directory for the module (key generation is the slow part); tests copy it."""
    directory = tmp_path_factory.mktemp("member") / "keys"
    keydir.init(directory, PAIR, fleet=FLEET)
    return directory


@pytest.fixture(scope="module")
def other_ca(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A second ``fleet keys init`` of the same fleet file: the same members, another CA."""
    directory = tmp_path_factory.mktemp("member") / "other"
    keydir.init(directory, PAIR, fleet=FLEET)
    return directory


@pytest.fixture
def keys(pristine: Path, tmp_path: Path) -> Path:
    """A fresh copy of the module's key directory, modes kept, for a test to spoil."""
    directory = tmp_path / "keys"
    shutil.copytree(pristine, directory)
    return directory


def refusal(directory: Path, cn: str = CN, **kwargs: object) -> str:
    """The one-line message ``member_files`` refuses ``cn``'s files with."""
    with pytest.raises(KeyFileError) as caught:
        member_files(directory, cn, **kwargs)  # type: ignore[arg-type]
    message = str(caught.value)
    assert "\n" not in message, message
    return message


def replace_member(directory: Path, cn: str, issued: certs.Issued) -> None:
    """Put ``issued`` in place of ``cn``'s certificate and key (the key staying 0600)."""
    cert_path(directory, cn).write_bytes(issued.cert_pem)
    key_path(directory, cn).write_bytes(issued.key_pem)
    os.chmod(key_path(directory, cn), 0o600)


def the_ca(directory: Path) -> certs.Issued:
    return certs.Issued((directory / CA_KEY).read_bytes(), (directory / CA_CERT).read_bytes())


def made_at(directory: Path, cn: str = CN) -> dt.datetime:
    """A moment at which the CA's and ``cn``'s certificates in ``directory`` are both valid,
    read from the certificates themselves: the later of their not-valid-before dates.

    The tests take their clock from here, not from the time the module was imported: the
    module's key directory is made when its first test runs, which on a loaded machine can be
    minutes after the import (more than the certificates are backdated)."""
    return max(
        x509.load_pem_x509_certificate(path.read_bytes()).not_valid_before_utc
        for path in (directory / CA_CERT, cert_path(directory, cn))
    )


def test_a_good_member_passes_with_absolute_paths(keys: Path) -> None:
    files = member_files(keys, CN, members=MEMBERS, now=made_at(keys))
    root = keys.resolve()
    assert files == MemberFiles(root / CA_CERT, root / f"{CN}.pem", root / f"{CN}.key")
    for cn in MEMBERS:  # and every member of the fleet, the router included
        assert member_files(keys, cn, members=MEMBERS).certificate.name == f"{cn}.pem"


def test_no_such_directory(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere"
    message = refusal(missing)
    assert str(missing) in message
    assert "no such key directory" in message


@pytest.mark.parametrize("name", [CA_CERT, f"{CN}.pem", f"{CN}.key"])
def test_a_missing_file_is_named(keys: Path, name: str) -> None:
    (keys / name).unlink()
    message = refusal(keys)
    assert message.startswith(f"{keys.resolve() / name} is missing"), message


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o660])
def test_a_private_key_others_may_read_is_refused(keys: Path, mode: int) -> None:
    key = keys / f"{CN}.key"
    os.chmod(key, mode)
    message = refusal(keys)
    assert message.startswith(f"{key.resolve()} has mode {mode:04o}"), message
    assert f"chmod 600 {key.resolve()}" in message


def test_a_private_key_of_mode_0400_is_fine(keys: Path) -> None:
    os.chmod(keys / f"{CN}.key", 0o400)
    assert member_files(keys, CN).private_key.name == f"{CN}.key"


@pytest.mark.parametrize(
    ("name", "problem"),
    [
        (CA_CERT, "is not a PEM certificate"),
        (f"{CN}.pem", "is not a PEM certificate"),
        (f"{CN}.key", "is not an unencrypted PEM private key"),
    ],
)
def test_a_file_that_is_not_pem_is_named(keys: Path, name: str, problem: str) -> None:
    (keys / name).write_text("not a PEM file\n")
    message = refusal(keys)
    assert message == f"{keys.resolve() / name} {problem}"


def test_a_certificate_pem_in_place_of_the_key_is_not_a_key(keys: Path) -> None:
    shutil.copyfile(keys / f"{CN}.pem", keys / f"{CN}.key")  # keeps the key's mode 0600
    assert refusal(keys) == f"{keys.resolve() / CN}.key is not an unencrypted PEM private key"


def test_a_key_that_is_not_the_certificates(keys: Path) -> None:
    shutil.copyfile(keys / "agent-r2.key", keys / f"{CN}.key")
    root = keys.resolve()
    assert refusal(keys) == f"{root / CN}.key is not the key of {root / CN}.pem"


def test_another_members_certificate(keys: Path) -> None:
    for ext in ("pem", "key"):  # a matching pair, only not agent-r1's
        shutil.copyfile(keys / f"guard-r1.{ext}", keys / f"{CN}.{ext}")
    message = refusal(keys, members=MEMBERS)
    assert message == f"{keys.resolve() / CN}.pem is 'guard-r1''s certificate, not 'agent-r1''s"


def test_a_certificate_of_someone_not_in_the_fleet(keys: Path) -> None:
    # Signed by the fleet's CA, for a robot the fleet file no longer has (or never had).
    replace_member(keys, CN, certs.issue(the_ca(keys), "agent-r9", made_at(keys)))
    message = refusal(keys, members=MEMBERS, now=made_at(keys))
    assert message.startswith(f"{keys.resolve() / CN}.pem is for 'agent-r9', who is not in the")
    assert "members: router, bridge, sim, recorder, operator, agent-r1," in message
    # Without the fleet's members the process still refuses it: it is not agent-r1's.
    assert "'agent-r9''s certificate, not 'agent-r1''s" in refusal(keys)


def test_a_certificate_of_another_ca(keys: Path, other_ca: Path) -> None:
    for ext in ("pem", "key"):  # the other fleet's own agent-r1: right name, wrong signer
        shutil.copyfile(other_ca / f"{CN}.{ext}", keys / f"{CN}.{ext}")
    root = keys.resolve()
    message = refusal(keys, members=MEMBERS)
    assert message == f"{root / CN}.pem is not signed by {root / CA_CERT} (keys of another fleet?)"


def test_an_expired_certificate_is_named_with_its_date(keys: Path) -> None:
    now = made_at(keys)
    issued_at = now - dt.timedelta(days=3)
    replace_member(keys, CN, certs.issue(the_ca(keys), CN, issued_at, days=1))
    message = refusal(keys, members=MEMBERS, now=now)
    until = issued_at + dt.timedelta(days=1)
    assert message.startswith(f"{keys.resolve() / CN}.pem expired on {until:%Y-%m-%d %H:%M} UTC")
    assert "fleet keys init --force" in message


def test_a_whole_directory_made_long_ago_has_an_expired_ca(tmp_path: Path) -> None:
    old = tmp_path / "old"
    keydir.init(old, PAIR, fleet=FLEET, days=1, now=dt.datetime.now(dt.timezone.utc))
    message = refusal(old, members=MEMBERS, now=made_at(old) + dt.timedelta(days=10))
    assert message.startswith(f"{old.resolve() / CA_CERT} expired on "), message


def test_a_certificate_not_valid_yet_names_the_clock(keys: Path) -> None:
    now = made_at(keys)
    message = refusal(keys, now=now - dt.timedelta(days=30))
    assert message.startswith(f"{keys.resolve() / CA_CERT} is not valid before ")
    assert "clock" in message
    replace_member(keys, CN, certs.issue(the_ca(keys), CN, now + dt.timedelta(days=2)))
    message = refusal(keys, now=now)
    assert message.startswith(f"{keys.resolve() / CN}.pem is not valid before ")


# The same lines from the command line, before any session is opened (so no router is needed).


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", *args],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
        check=False,
    )


def one_line(result: subprocess.CompletedProcess[str]) -> str:
    """The single line a refused start gives on stderr (exit 2, nothing on stdout)."""
    assert result.returncode == 2, result.stdout + result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    return lines[0]


Spoil = Callable[[Path], Path]


def _missing_key(directory: Path) -> Path:
    (directory / "guard-r1.key").unlink()
    return directory / "guard-r1.key"


def _readable_key(directory: Path) -> Path:
    os.chmod(directory / "guard-r1.key", 0o644)
    return directory / "guard-r1.key"


@pytest.mark.parametrize(
    ("spoil", "problem"), [(_missing_key, "is missing"), (_readable_key, "0644")]
)
def test_robot_guard_refuses_its_key_in_one_line(keys: Path, spoil: Spoil, problem: str) -> None:
    bad = spoil(keys)
    line = one_line(run("robot_guard", str(PAIR), "--robot", "r1", "--tls", str(keys)))
    assert str(bad.resolve()) in line, line
    assert problem in line, line
    assert line.startswith("[robot-guard r1] ")


def test_the_router_refuses_a_key_dir_without_router_json5(keys: Path) -> None:
    (keys / ROUTER_CONFIG).unlink()
    line = one_line(run("fleet", "router", "--tls", str(keys), "--listen", "tls/127.0.0.1:9"))
    assert line == f"fleet router: {keys / ROUTER_CONFIG} is missing (fleet keys init writes it)"


def test_the_router_refuses_its_own_readable_key(keys: Path) -> None:
    os.chmod(keys / "router.key", 0o644)
    line = one_line(run("fleet", "router", "--tls", str(keys)))
    assert line.startswith(f"fleet router: {(keys / 'router.key').resolve()} has mode 0644")

"""The shared Zenoh flags become one configuration: --lease and --tls among them."""

from __future__ import annotations

import argparse
import json
import threading
import time
from pathlib import Path

import pytest
import zenoh

from fleet.config.loader import load_team
from fleet.node.loop import StopFlag
from fleet.node.zsession import (
    add_zenoh_args,
    config_from_args,
    open_session,
    tls_dir,
    zenoh_config,
)
from fleet.security import keydir
from lab.bench.transport import free_port


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="x")
    add_zenoh_args(p)
    return p


def test_the_lease_flag_sets_the_link_lease_in_milliseconds() -> None:
    config = config_from_args(_parser().parse_args(["--lease", "0.5"]))
    assert json.loads(config.get_json("transport/link/tx/lease")) == 500


def test_without_the_flag_zenohs_default_lease_stays() -> None:
    default = json.loads(zenoh_config().get_json("transport/link/tx/lease"))
    config = config_from_args(_parser().parse_args([]))
    assert json.loads(config.get_json("transport/link/tx/lease")) == default == 10000


@pytest.mark.parametrize("value", ["0", "-1", "0.05", "abc", "nan", "1e9"])
def test_a_lease_out_of_range_is_a_usage_error(
    value: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as info:
        _parser().parse_args(["--lease", value])
    assert info.value.code == 2
    assert "--lease" in capsys.readouterr().err


# -- --tls DIR: a client of the secured router, with the member's own certificate -------------

PAIR = Path(__file__).resolve().parents[3] / "deploy" / "scenarios" / "pair.toml"


@pytest.fixture(scope="module")
def keys_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    directory = tmp_path_factory.mktemp("keys") / "k"
    keydir.init(directory, PAIR, fleet="t", listen="tls/127.0.0.1:17999")
    return directory


def _get(config: zenoh.Config, key: str) -> object:
    return json.loads(config.get_json(key))


def test_tls_makes_a_client_over_tls_with_the_members_own_files(keys_dir: Path) -> None:
    args = _parser().parse_args(["--tls", str(keys_dir), "--connect", "tcp/10.0.0.5:7447"])
    config = config_from_args(args, "agent-r1", load_team(PAIR))
    assert _get(config, "mode") == "client"
    assert _get(config, "connect/endpoints") == ["tls/10.0.0.5:7447"]  # tcp/ put on tls/
    assert _get(config, "scouting/multicast/enabled") is False
    assert _get(config, "transport/link/tls/enable_mtls") is True
    root = keys_dir.resolve()
    assert _get(config, "transport/link/tls/connect_certificate") == str(root / "agent-r1.pem")
    assert _get(config, "transport/link/tls/connect_private_key") == str(root / "agent-r1.key")
    assert _get(config, "transport/link/tls/root_ca_certificate") == str(root / "ca.pem")


def test_tls_without_an_endpoint_joins_the_router_keys_init_was_given(keys_dir: Path) -> None:
    config = config_from_args(_parser().parse_args(["--tls", str(keys_dir)]), "operator")
    assert _get(config, "connect/endpoints") == ["tls/127.0.0.1:17999"]


@pytest.mark.parametrize(
    ("flags", "problem"),
    [
        (["--mode", "peer"], "client of the router, not a peer"),
        (["--listen", "tcp/127.0.0.1:0"], "listens on nothing"),
        (["--connect", "udp/127.0.0.1:7447"], "expected a tcp/ or tls/ endpoint"),
    ],
)
def test_tls_refuses_what_would_bypass_the_routers_access_control(
    keys_dir: Path, flags: list[str], problem: str
) -> None:
    args = _parser().parse_args(["--tls", str(keys_dir), *flags])
    with pytest.raises(ValueError, match=problem):
        config_from_args(args, "bridge")


def test_a_command_with_no_member_cannot_join_a_secured_fleet(keys_dir: Path) -> None:
    with pytest.raises(ValueError, match="cannot join a secured fleet"):
        config_from_args(_parser().parse_args(["--tls", str(keys_dir)]))


def test_the_fleet_files_security_dir_is_used_relative_to_the_file(
    keys_dir: Path, tmp_path: Path
) -> None:
    text = (PAIR.parent.parent / "fleets" / "lab.toml").read_text()
    fleet_file = tmp_path / "site" / "lab.toml"
    fleet_file.parent.mkdir()
    (tmp_path / "keys").symlink_to(keys_dir)
    security = '\n[security]\ndir = "../keys"\n[control]\n'
    fleet_file.write_text(text.replace("\n[control]\n", security))
    team = load_team(fleet_file)
    assert team.security_dir is not None
    assert Path(team.security_dir).resolve() == keys_dir.resolve()
    assert tls_dir(_parser().parse_args([]), team) == Path(team.security_dir)
    assert tls_dir(_parser().parse_args(["--tls", "/elsewhere"]), team) == Path("/elsewhere")
    # pair.toml's team has r1..r4, lab.toml r1..r5: agent-r1's files are in the keys either way
    config = config_from_args(_parser().parse_args([]), "agent-r1", team)
    assert _get(config, "mode") == "client"


def test_without_tls_or_security_dir_nothing_changes() -> None:
    team = load_team(PAIR.parent.parent / "fleets" / "lab.toml")
    assert team.security_dir is None
    config = config_from_args(_parser().parse_args([]), "agent-r1", team)
    assert _get(config, "transport/link/tls/connect_certificate") is None
    assert _get(config, "transport/link/tls/enable_mtls") is None


def _nobody() -> zenoh.Config:
    """A client of a router that is not there."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    return zenoh_config(mode="client", connect=[endpoint], multicast_scouting=False)


def test_open_session_gives_up_after_its_bound_with_zenohs_error() -> None:
    said: list[str] = []
    started = time.monotonic()
    with pytest.raises(zenoh.ZError):
        open_session(_nobody(), StopFlag(install=False), wait=0.6, log=said.append)
    assert 0.6 <= time.monotonic() - started < 3.0
    assert len(said) == 1
    assert "trying again for up to 0.6 s" in said[0]


def test_a_stop_ends_open_sessions_wait_at_once() -> None:
    stop = StopFlag(install=False)
    threading.Timer(0.3, stop.set).start()
    started = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        open_session(_nobody(), stop, wait=30.0)
    assert time.monotonic() - started < 2.0

"""``fleet keys init`` / ``add``: the files and their modes, the certificates, and the router's
access-control rules, read back as Zenoh would apply them (deny unless a rule allows)."""

from __future__ import annotations

import json
import shutil
import stat
from pathlib import Path
from typing import Any

import pytest
import zenoh
from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization

from fleet.security.keydir import CA_CERT, CA_KEY, META, ROUTER_CONFIG
from lab.cli import cli

LAB = Path(__file__).parents[3] / "deploy" / "fleets" / "lab.toml"
ROBOTS = ("r1", "r2", "r3", "r4", "r5")
FIXED = ("router", "bridge", "sim", "recorder", "operator")
MEMBERS = FIXED + tuple(f"{k}-{r}" for r in ROBOTS for k in ("agent", "guard"))
P = "fleet/lab"


def _init(directory: Path, *extra: str, team: Path = LAB) -> int:
    return cli(["keys", "init", str(directory), "--team", str(team), "--fleet", "lab", *extra])


@pytest.fixture(scope="module")
def keydir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    directory = tmp_path_factory.mktemp("keys") / "lab"
    assert _init(directory) == 0
    return directory


@pytest.fixture(scope="module")
def config(keydir: Path) -> dict[str, Any]:
    loaded: dict[str, Any] = json.loads((keydir / ROUTER_CONFIG).read_text())
    return loaded


def _cert(path: Path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


# Files and certificates.


def test_init_writes_the_layout_with_private_keys_0600(keydir: Path) -> None:
    expected = {CA_CERT, CA_KEY, ROUTER_CONFIG, META}
    expected |= {f"{cn}.{ext}" for cn in MEMBERS for ext in ("pem", "key")}
    assert {p.name for p in keydir.iterdir()} == expected
    for path in keydir.iterdir():
        assert _mode(path) == (0o600 if path.suffix == ".key" else 0o644), path.name
    assert _mode(keydir) == 0o700


def test_every_certificate_has_its_common_name_and_verifies_against_the_ca(keydir: Path) -> None:
    ca = _cert(keydir / CA_CERT)
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    for cn in MEMBERS:
        cert = _cert(keydir / f"{cn}.pem")
        names = cert.subject.get_attributes_for_oid(x509.oid.NameOID.COMMON_NAME)
        assert [n.value for n in names] == [cn]
        cert.verify_directly_issued_by(ca)
        assert not cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
        key = serialization.load_pem_private_key((keydir / f"{cn}.key").read_bytes(), None)
        assert key.public_key() == cert.public_key(), cn


def test_a_certificate_of_another_ca_does_not_verify(keydir: Path, tmp_path: Path) -> None:
    assert _init(tmp_path / "other") == 0
    with pytest.raises(InvalidSignature):  # same issuer name, another key
        _cert(tmp_path / "other" / "agent-r1.pem").verify_directly_issued_by(
            _cert(keydir / CA_CERT)
        )


def test_the_router_certificate_names_the_hosts_clients_dial(keydir: Path) -> None:
    san = _cert(keydir / "router.pem").extensions.get_extension_for_class(
        x509.SubjectAlternativeName
    )
    assert "localhost" in san.value.get_values_for_type(x509.DNSName)
    ips = {str(ip) for ip in san.value.get_values_for_type(x509.IPAddress)}
    assert {"192.168.1.10", "127.0.0.1"} <= ips  # lab.toml's router, and loopback


# Refusals, --force, keys add.


def test_an_existing_non_empty_dir_is_refused_without_force(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    directory = tmp_path / "k"
    directory.mkdir()
    (directory / "notes.txt").write_text("mine")
    capsys.readouterr()
    assert _init(directory) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "--force" in err
    assert str(directory) in err
    assert [p.name for p in directory.iterdir()] == ["notes.txt"]


def test_an_empty_existing_dir_is_taken(tmp_path: Path) -> None:
    assert _init(tmp_path) == 0
    assert (tmp_path / "agent-r5.key").is_file()


def test_force_writes_a_new_ca_over_the_old(tmp_path: Path) -> None:
    assert _init(tmp_path / "k") == 0
    old = (tmp_path / "k" / CA_CERT).read_bytes()
    assert _init(tmp_path / "k", "--force") == 0
    assert (tmp_path / "k" / CA_CERT).read_bytes() != old
    _cert(tmp_path / "k" / "guard-r3.pem").verify_directly_issued_by(
        _cert(tmp_path / "k" / CA_CERT)
    )


def _with_r6(tmp_path: Path) -> Path:
    team = tmp_path / "lab.toml"
    shutil.copy(LAB, team)
    return team


R6 = '\n[[robots]]\nid = "r6"\nmodel = "waffle_pi"\nnamespace = "tb3_6"\npose = [0.0, -0.5, 0.0]\n'


def test_keys_add_signs_a_new_robot_and_grants_it_in_the_router_config(tmp_path: Path) -> None:
    team = _with_r6(tmp_path)
    directory = tmp_path / "k"
    assert _init(directory, team=team) == 0
    before = json.loads((directory / ROUTER_CONFIG).read_text())
    assert "agent-r6" not in _policies(before)
    with team.open("a") as f:
        f.write(R6)
    assert cli(["keys", "add", str(directory), "--robot", "r6"]) == 0
    ca = _cert(directory / CA_CERT)
    for cn in ("agent-r6", "guard-r6"):
        _cert(directory / f"{cn}.pem").verify_directly_issued_by(ca)
        assert _mode(directory / f"{cn}.key") == 0o600
    after = json.loads((directory / ROUTER_CONFIG).read_text())
    assert _allowed(after, "agent-r6", "ingress", "put", f"{P}/robots/r6/cmd")
    assert _allowed(after, "guard-r6", "ingress", "put", "tb3_6/cmd_vel")
    assert _allowed(after, "agent-r1", "ingress", "put", f"{P}/robots/r1/cmd")  # kept


def test_keys_add_refuses_an_existing_member_a_stranger_and_a_dir_without_ca_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    team = _with_r6(tmp_path)
    directory = tmp_path / "k"
    assert _init(directory, team=team) == 0
    capsys.readouterr()
    assert cli(["keys", "add", str(directory), "--robot", "r2"]) == 2
    assert "agent-r2 already has keys" in capsys.readouterr().err
    assert cli(["keys", "add", str(directory), "--robot", "r6"]) == 2
    err = capsys.readouterr().err
    assert "'r6' is not in" in err
    assert err.count("\n") == 1
    assert not (directory / "agent-r6.pem").exists()
    with team.open("a") as f:
        f.write(R6)
    (directory / CA_KEY).unlink()
    assert cli(["keys", "add", str(directory), "--robot", "r6"]) == 2
    assert "ca.key is missing" in capsys.readouterr().err
    assert not (directory / "agent-r6.pem").exists()


# The router config: Zenoh accepts it; TLS; the rules.


def test_zenoh_accepts_the_router_config(keydir: Path) -> None:
    zenoh.Config.from_json5((keydir / ROUTER_CONFIG).read_text())


def test_the_router_listens_on_tls_with_mutual_tls_and_the_directory_files(
    keydir: Path, config: dict[str, Any]
) -> None:
    assert config["mode"] == "router"
    assert config["listen"]["endpoints"] == ["tls/192.168.1.10:7447"]
    tls = config["transport"]["link"]["tls"]
    assert tls["enable_mtls"] is True
    root = keydir.resolve()
    assert tls["root_ca_certificate"] == str(root / CA_CERT)
    assert tls["listen_certificate"] == str(root / "router.pem")
    assert tls["listen_private_key"] == str(root / "router.key")
    acl_ = config["access_control"]
    assert acl_["enabled"] is True
    assert acl_["default_permission"] == "deny"


def test_listen_flag_sets_the_endpoint(tmp_path: Path) -> None:
    assert _init(tmp_path / "k", "--listen", "tcp/127.0.0.1:7999") == 0
    config = json.loads((tmp_path / "k" / ROUTER_CONFIG).read_text())
    assert config["listen"]["endpoints"] == ["tls/127.0.0.1:7999"]


def _policies(config: dict[str, Any]) -> dict[str, list[dict[str, Any]]]:
    """Common name -> the rules its policies give it."""
    ac = config["access_control"]
    rules = {r["id"]: r for r in ac["rules"]}
    subjects = {s["id"]: s["cert_common_names"] for s in ac["subjects"]}
    out: dict[str, list[dict[str, Any]]] = {}
    for policy in ac["policies"]:
        for subject in policy["subjects"]:
            for cn in subjects[subject]:
                out.setdefault(cn, []).extend(rules[r] for r in policy["rules"])
    return out


def _allowed(config: dict[str, Any], cn: str, flow: str, message: str, key: str) -> bool:
    """Whether Zenoh's ACL lets ``cn`` do ``message`` on ``key`` in ``flow``: only allow rules
    are generated and the default denies, so: some rule of ``cn`` whose keys include ``key``."""
    assert config["access_control"]["default_permission"] == "deny"
    for rule in _policies(config).get(cn, []):
        assert rule["permission"] == "allow"
        if flow not in rule["flows"] or message not in rule["messages"]:
            continue
        if any(zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key)) for k in rule["key_exprs"]):
            return True
    return False


# Every key a member could try, concrete, and the wider expressions a subscriber could ask.
PROBES = [
    f"{P}/mocap/frame",
    f"{P}/sim/truth",
    f"{P}/estop",
    f"{P}/estop/latch",
    f"{P}/recorder/alive",
    *(
        f"{P}/robots/{r}/{k}"
        for r in ROBOTS
        for k in ("cmd", "telemetry", "alive", "base", "guard")
    ),
    *(f"tb3_{r[1]}/cmd_vel" for r in ROBOTS),
    "fleet/other/mocap/frame",
]
WIDE = [f"{P}/**", f"{P}/robots/**", f"{P}/robots/*/cmd", "**"]


def _can(config: dict[str, Any], flow: str, message: str, keys: list[str]) -> dict[str, set[str]]:
    return {cn: {k for k in keys if _allowed(config, cn, flow, message, k)} for cn in MEMBERS}


def _expect(**by_member: set[str]) -> dict[str, set[str]]:
    return {cn: by_member.get(cn.replace("-", "_"), set()) for cn in MEMBERS}


def test_each_member_puts_exactly_its_own_keys(config: dict[str, Any]) -> None:
    robot = {f"agent_{r}": {f"{P}/robots/{r}/cmd", f"{P}/robots/{r}/telemetry"} for r in ROBOTS}
    guard = {
        f"guard_{r}": {f"{P}/robots/{r}/base", f"{P}/robots/{r}/guard", f"tb3_{r[1]}/cmd_vel"}
        for r in ROBOTS
    }
    assert _can(config, "ingress", "put", PROBES) == _expect(
        bridge={f"{P}/mocap/frame"},
        sim={f"{P}/sim/truth"},
        operator={f"{P}/estop"},
        **robot,
        **guard,
    )


def test_the_named_denials(config: dict[str, Any]) -> None:
    assert not _allowed(config, "agent-r2", "ingress", "put", f"{P}/robots/r1/cmd")
    assert not _allowed(config, "guard-r2", "ingress", "put", "tb3_1/cmd_vel")
    putters_of_frame = {
        cn for cn in MEMBERS if _allowed(config, cn, "ingress", "put", f"{P}/mocap/frame")
    }
    assert putters_of_frame == {"bridge"}
    assert not any(
        _allowed(config, "recorder", "ingress", m, k)
        for k in PROBES
        for m in ("put", "delete", "reply")
    )
    assert not any(_allowed(config, cn, "ingress", "delete", k) for cn in MEMBERS for k in PROBES)
    assert "router" not in _policies(config)  # no client session: nothing to allow


def test_each_member_receives_exactly_what_it_subscribes(config: dict[str, Any]) -> None:
    agents = {f"agent_{r}": {f"{P}/mocap/frame", f"{P}/robots/{r}/guard"} for r in ROBOTS}
    # and the latch (the deadman) and the frames (their seq and stamp bound the commands)
    guards = {
        f"guard_{r}": {f"{P}/robots/{r}/cmd", f"{P}/estop", f"{P}/estop/latch", f"{P}/mocap/frame"}
        for r in ROBOTS
    }
    fleet_keys = {k for k in PROBES if k.startswith(f"{P}/")}
    # fleet status: what each robot's agent and guard say, and the frames; not the base
    # commands, the e-stops or the recorder's token
    status = {
        f"{P}/mocap/frame",
        f"{P}/sim/truth",
        f"{P}/estop/latch",
        *(f"{P}/robots/{r}/{k}" for r in ROBOTS for k in ("cmd", "telemetry", "guard")),
    }
    assert _can(config, "egress", "put", PROBES) == _expect(
        bridge={f"{P}/sim/truth", *(f"{P}/robots/{r}/guard" for r in ROBOTS)},
        sim={f"{P}/robots/{r}/base" for r in ROBOTS},
        recorder=fleet_keys,
        operator=status,
        **agents,
        **guards,
    )
    assert _can(config, "ingress", "declare_subscriber", WIDE) == _expect(
        recorder={f"{P}/**", f"{P}/robots/**", f"{P}/robots/*/cmd"},
        operator={f"{P}/robots/*/cmd"},
    )


def test_liveliness_tokens_and_watchers(config: dict[str, Any]) -> None:
    assert _can(config, "ingress", "liveliness_token", PROBES) == _expect(
        recorder={f"{P}/recorder/alive"},
        **{f"agent_{r}": {f"{P}/robots/{r}/alive"} for r in ROBOTS},
        **{f"guard_{r}": {f"{P}/robots/{r}/guard"} for r in ROBOTS},
    )
    watched = _can(config, "egress", "liveliness_token", PROBES)
    assert watched["guard-r1"] == {f"{P}/robots/r1/alive"}
    assert watched["bridge"] == {f"{P}/robots/{r}/{k}" for r in ROBOTS for k in ("alive", "guard")}
    assert watched["agent-r1"] == set()
    assert watched["operator"] == {  # fleet status: who runs, and whether a recorder does
        f"{P}/recorder/alive",
        *(f"{P}/robots/{r}/{k}" for r in ROBOTS for k in ("alive", "guard")),
    }


def test_the_operator_the_bridge_and_each_agent_query_guards_and_only_guards_answer(
    config: dict[str, Any],
) -> None:
    """The operator and the bridge ask every guard (``fleet stop``'s confirmations; the bridge's
    start), an agent its own guard (its start: is the robot armed?)."""
    every_guard = {f"{P}/robots/*/guard", *(f"{P}/robots/{r}/guard" for r in ROBOTS)}
    asks = _can(config, "ingress", "query", [f"{P}/robots/*/guard", *PROBES])
    assert asks == _expect(
        operator=every_guard | {f"{P}/estop/latch"},  # and what the latch holds
        bridge=every_guard,
        **{f"agent_{r}": {f"{P}/robots/{r}/guard"} for r in ROBOTS},
    )
    assert _can(config, "egress", "reply", PROBES) == _expect(
        operator=every_guard - {f"{P}/robots/*/guard"} | {f"{P}/estop/latch"},
        bridge=every_guard - {f"{P}/robots/*/guard"},
        **{f"agent_{r}": {f"{P}/robots/{r}/guard"} for r in ROBOTS},
    )
    answers = _can(config, "ingress", "reply", PROBES)
    assert answers == _expect(**{f"guard_{r}": {f"{P}/robots/{r}/guard"} for r in ROBOTS})


def test_members_that_put_or_query_learn_who_listens_or_answers(config: dict[str, Any]) -> None:
    """A client puts (queries) only where it knows of a subscriber (queryable): the putters see
    the others' subscriptions, the queriers the queryables, and nobody else either."""
    learns = _can(config, "egress", "declare_subscriber", [f"{P}/**"])
    assert {cn for cn, ks in learns.items() if ks} == {
        "bridge",
        "sim",
        "operator",
        *(f"{k}-{r}" for r in ROBOTS for k in ("agent", "guard")),
    }
    ros2 = _can(config, "egress", "declare_subscriber", ["tb3_1/cmd_vel"])
    assert {cn for cn, ks in ros2.items() if ks} == {"guard-r1"}  # its base's bridge listens there
    answers = _can(config, "egress", "declare_queryable", [f"{P}/**"])
    assert {cn for cn, ks in answers.items() if ks} == {
        "operator",
        "bridge",
        *(f"agent-{r}" for r in ROBOTS),
    }


def test_a_scenario_without_router_or_namespaces(tmp_path: Path) -> None:
    """A scenario file: the loopback endpoint, and guards with no ROS 2 key to put."""
    scenario = LAB.parents[1] / "scenarios" / "big-team.toml"
    assert cli(["keys", "init", str(tmp_path / "k"), "--team", str(scenario)]) == 0
    config = json.loads((tmp_path / "k" / ROUTER_CONFIG).read_text())
    assert config["listen"]["endpoints"] == ["tls/127.0.0.1:7447"]
    guard_puts = [
        r["key_exprs"]
        for r in config["access_control"]["rules"]
        if r["id"] == "guard-r1 put ingress"
    ]
    d = "fleet/default"
    assert guard_puts == [[f"{d}/robots/r1/base", f"{d}/robots/r1/guard"]]

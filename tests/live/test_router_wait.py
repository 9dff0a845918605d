"""A secured client started before its router waits for it (issue 22): ``robot-agent`` and
``robot-guard`` with ``--tls`` are Zenoh clients, which used to exit at once ("Unable to connect
to any of ...") when the router was not up yet; now they try again for up to
``fleet.node.zsession.ROUTER_WAIT`` s, as a peer does, and SIGINT still stops them."""

from __future__ import annotations

import signal
from pathlib import Path

import psutil  # type: ignore[import-untyped]  # pulled in by rerun-sdk; no stubs installed
import pytest

from fleet.security import keydir
from tests.conftest import wait_until
from tests.live.procs import ROOT, Processes, free_port, unique_fleet

PAIR = ROOT / "deploy" / "scenarios" / "pair.toml"


def _linked(pid: int, port: int) -> bool:
    """Whether process ``pid`` holds an established TCP connection to ``port``."""
    conns = psutil.Process(pid).net_connections(kind="tcp")
    return any(c.raddr and c.raddr.port == port and c.status == "ESTABLISHED" for c in conns)


@pytest.mark.parametrize("program", ["robot_agent", "robot_guard"])
def test_a_secured_client_waits_for_its_router_and_joins_it(
    procs: Processes, tmp_path: Path, program: str
) -> None:
    port, fleet = free_port(), unique_fleet("wait")
    keys = tmp_path / "keys"
    keydir.init(keys, PAIR, fleet=fleet, listen=f"tls/127.0.0.1:{port}")
    client = procs.start("-m", program, str(PAIR), "--robot", "r1", "--tls", str(keys))
    wait_until(
        lambda: "no router answers" in client.output() or client.proc.poll() is not None,
        20.0,
        "the wait to be said",
    )
    assert f"tls/127.0.0.1:{port}" in client.output()
    assert client.proc.poll() is None, client.output()  # before: exit 1 at once
    procs.start("-m", "fleet", "router", "--tls", str(keys), "--listen", f"tls/127.0.0.1:{port}")
    wait_until(lambda: _linked(client.pid, port), 20.0, "the client to join the router")
    assert client.proc.poll() is None, client.output()
    assert client.stop(signal.SIGINT) == 0, client.output()


def test_sigint_ends_the_wait(procs: Processes, tmp_path: Path) -> None:
    port, fleet = free_port(), unique_fleet("wait")
    keys = tmp_path / "keys"
    keydir.init(keys, PAIR, fleet=fleet, listen=f"tls/127.0.0.1:{port}")
    agent = procs.start("-m", "robot_agent", str(PAIR), "--robot", "r1", "--tls", str(keys))
    wait_until(lambda: "no router answers" in agent.output(), 20.0, "the wait to be said")
    assert agent.stop(signal.SIGINT, timeout=5.0) == 0, agent.output()

"""``free_port`` under pytest-xdist: each worker draws from its own block of ports, below the
kernel's ephemeral range, in turn, skipping a port something holds; outside xdist, the
kernel's choice. Two workers' tests then never get the same port for their routers."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from lab.bench import transport
from lab.bench.transport import free_port

EPHEMERAL_LOW = 32768  # where Linux's default ip_local_port_range starts


def _draws(monkeypatch: pytest.MonkeyPatch, worker: str, n: int) -> list[int]:
    monkeypatch.setenv("PYTEST_XDIST_WORKER", worker)
    monkeypatch.setattr(transport, "_last", None)
    return [free_port() for _ in range(n)]


def test_each_worker_draws_distinct_ports_from_its_own_block(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    gw0, gw1 = _draws(monkeypatch, "gw0", 50), _draws(monkeypatch, "gw1", 50)
    assert len(set(gw0)) == len(gw0)
    assert len(set(gw1)) == len(gw1)
    assert all(20000 <= p < 21000 for p in gw0), gw0
    assert all(21000 <= p < 22000 for p in gw1), gw1
    assert max(gw0 + gw1) < EPHEMERAL_LOW


def test_a_port_something_holds_is_skipped(monkeypatch: pytest.MonkeyPatch) -> None:
    port = _draws(monkeypatch, "gw3", 1)[0]  # gw3: ports 23000-23999
    with socket.socket() as held:
        held.bind(("127.0.0.1", port))
        held.listen()
        monkeypatch.setattr(transport, "_last", port - 1)  # so that port is the next in turn
        drawn = free_port()
    assert drawn != port
    assert 23000 <= drawn < 24000, drawn


def test_outside_xdist_the_kernel_chooses(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("PYTEST_XDIST_WORKER", raising=False)
    low = int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    port = free_port()
    assert port >= low, port  # an ephemeral port: not a worker's block
    with socket.socket() as s:
        s.bind(("127.0.0.1", port))  # and free

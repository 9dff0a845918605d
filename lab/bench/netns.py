"""Linux network namespaces for multi-host runs on one machine: a hub and one host per agent.

Used by ``tests/live/test_multihost.py`` and ``fleet bench multihost``.

:class:`Hosts` makes a ``hub`` namespace (router, bridge, sim) and ``n`` host namespaces, each
linked to the hub by its own veth pair on its own /30 subnet and to nothing else, plus one veth
from the test's own namespace to the hub, so that the test's Zenoh client can watch. Every name
carries a random tag, so that runs never share devices; :meth:`Hosts.close` deletes the
namespaces (their veths go with them). :func:`unavailable` says why namespaces can't be made
here (not root, no ``ip``, no permission), or None.
"""

from __future__ import annotations

import ipaddress
import os
import random
import shutil
import subprocess
import uuid
from typing import TYPE_CHECKING

from fleet.node.closing import Closing

if TYPE_CHECKING:
    pass  # typing.Self from Python 3.11


def _ip(*args: str) -> None:
    done = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10.0)
    if done.returncode != 0:
        raise OSError(f"ip {' '.join(args)}: {done.stderr.strip()}")


def unavailable() -> str | None:
    """Why network namespaces can't be made on this machine, or None if they can."""
    if shutil.which("ip") is None:
        return "no `ip` command (iproute2)"
    if os.geteuid() != 0:
        return "network namespaces need root"
    probe = f"fx-probe-{uuid.uuid4().hex[:6]}"
    try:
        _ip("netns", "add", probe)
    except (OSError, subprocess.TimeoutExpired) as err:
        return f"cannot create a network namespace: {err}"
    _ip("netns", "del", probe)
    return None


class Hosts(Closing):
    """A hub namespace and ``n`` host namespaces joined to it by veth pairs (see module doc)."""

    def __init__(self, n: int) -> None:
        self.tag = uuid.uuid4().hex[:5]
        self.hub = f"fx-{self.tag}-hub"
        self.hosts = [f"fx-{self.tag}-h{k}" for k in range(n)]
        # a random 10.x.y.0/24, split into /30 links: 0 for the test, k + 1 for host k
        used = subprocess.run(["ip", "-o", "-4", "addr"], capture_output=True, text=True).stdout
        while True:
            second, third = random.randrange(64, 250), random.randrange(256)
            net = ipaddress.IPv4Network(f"10.{second}.{third}.0/24")
            prefix = str(net.network_address).rsplit(".", 1)[0]
            if f"inet {prefix}." not in used:
                break
        self._links = list(net.subnets(new_prefix=30))
        self._made: list[str] = []
        try:
            self._build()
        except BaseException:
            self.close()
            raise

    def _pair(self, link: int) -> tuple[str, str]:
        """The two addresses of a /30 link: (hub side, far side)."""
        a, b = self._links[link].hosts()
        return str(a), str(b)

    @property
    def watch_address(self) -> str:
        """The hub's address on the test's link (where the router listens for the test)."""
        return self._pair(0)[0]

    def hub_address(self, k: int) -> str:
        """The hub's address on host ``k``'s link."""
        return self._pair(k + 1)[0]

    def _device(self, k: int) -> str:
        return f"fx{self.tag}h{k}"  # the hub's end of host k's veth (<= 15 characters)

    def _build(self) -> None:
        for ns in (self.hub, *self.hosts):
            _ip("netns", "add", ns)
            self._made.append(ns)
            _ip("-n", ns, "link", "set", "lo", "up")
        hub_end, test_end = self._pair(0)
        outer = f"fx{self.tag}t"
        _ip("link", "add", outer, "type", "veth", "peer", "name", f"{outer}h", "netns", self.hub)
        _ip("addr", "add", f"{test_end}/30", "dev", outer)
        _ip("link", "set", outer, "up")
        _ip("-n", self.hub, "addr", "add", f"{hub_end}/30", "dev", f"{outer}h")
        _ip("-n", self.hub, "link", "set", f"{outer}h", "up")
        for k, ns in enumerate(self.hosts):
            hub_end, far_end = self._pair(k + 1)
            dev = self._device(k)
            _ip(
                "-n",
                self.hub,
                "link",
                "add",
                dev,
                "type",
                "veth",
                "peer",
                "name",
                "eth0",
                "netns",
                ns,
            )
            _ip("-n", self.hub, "addr", "add", f"{hub_end}/30", "dev", dev)
            _ip("-n", self.hub, "link", "set", dev, "up")
            _ip("-n", ns, "addr", "add", f"{far_end}/30", "dev", "eth0")
            _ip("-n", ns, "link", "set", "eth0", "up")

    def set_link(self, k: int, up: bool) -> None:
        """Bring host ``k``'s link up or down (its hub end: the host then hears nothing)."""
        _ip("-n", self.hub, "link", "set", self._device(k), "up" if up else "down")

    def exec_prefix(self, ns: str) -> list[str]:
        """The command prefix that runs a program inside namespace ``ns``."""
        return ["ip", "netns", "exec", ns]

    def close(self) -> None:
        """Delete every namespace made (and with them every veth); safe to call twice."""
        while self._made:
            ns = self._made.pop()
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10.0)

"""Network namespaces for the multi-host tests, and what a test does where they can't be made.

The namespaces themselves are :mod:`lab.bench.netns` (shared with ``fleet bench multihost``).
Where they can't be made (not root, no iproute2, no permission), :func:`need_namespaces` skips
the test with the reason; with ``FLEET_REQUIRE_NETNS=1`` in the environment (``.ci/run`` sets
it) it fails instead, so that a CI machine without them cannot pass by skipping the only test
of the lease and cut-link behaviour.
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import pytest

from lab.bench.netns import Hosts, unavailable

__all__ = ["REQUIRE", "Hosts", "need_namespaces", "required", "unavailable"]

REQUIRE = "FLEET_REQUIRE_NETNS"


def required(environ: Mapping[str, str] | None = None) -> bool:
    """Whether ``FLEET_REQUIRE_NETNS`` asks for namespaces: set, and not empty or ``0``."""
    value = (os.environ if environ is None else environ).get(REQUIRE, "").strip()
    return value not in ("", "0")


def need_namespaces(environ: Mapping[str, str] | None = None) -> None:
    """Return if network namespaces can be made here; otherwise skip the calling test with the
    reason, or fail it when :func:`required`."""
    why = unavailable()
    if why is None:
        return
    if required(environ):
        pytest.fail(f"{REQUIRE} is set and network namespaces can't be made: {why}", pytrace=False)
    pytest.skip(f"no network namespaces: {why} (set {REQUIRE}=1 to fail instead)")

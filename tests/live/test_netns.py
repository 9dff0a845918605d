"""tests.live.netns says why it can't make namespaces, so that multi-host tests skip cleanly."""

from __future__ import annotations

import os
import shutil

import pytest

from tests.live import netns


def test_without_root_the_reason_is_given(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(shutil, "which", lambda name: "/usr/sbin/ip")
    monkeypatch.setattr(os, "geteuid", lambda: 1000)
    assert netns.unavailable() == "network namespaces need root"


def test_without_iproute2_the_reason_is_given(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(shutil, "which", lambda name: None)
    assert netns.unavailable() == "no `ip` command (iproute2)"


def test_a_refused_namespace_gives_the_ip_commands_error(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args: str) -> None:
        raise OSError("ip netns add fx-probe: Operation not permitted")

    monkeypatch.setattr(shutil, "which", lambda name: "/usr/sbin/ip")
    monkeypatch.setattr(os, "geteuid", lambda: 0)
    monkeypatch.setattr(netns, "_ip", refuse)
    reason = netns.unavailable()
    assert reason is not None
    assert reason.startswith("cannot create a network namespace: ")
    assert "Operation not permitted" in reason

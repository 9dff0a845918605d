"""lab.bench.netns says why it can't make namespaces; tests.live.netns then skips, or fails
under FLEET_REQUIRE_NETNS=1."""

from __future__ import annotations

import os
import shutil

import pytest

from lab.bench import netns as made
from tests.conftest import ROOT
from tests.live import netns


def test_without_root_the_reason_is_given(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(shutil, "which", lambda name: "/usr/sbin/ip")
    monkeypatch.setattr(os, "geteuid", lambda: 1000)
    assert made.unavailable() == "network namespaces need root"


def test_without_iproute2_the_reason_is_given(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(shutil, "which", lambda name: None)
    assert made.unavailable() == "no `ip` command (iproute2)"


def test_a_refused_namespace_gives_the_ip_commands_error(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args: str) -> None:
        raise OSError("ip netns add fx-probe: Operation not permitted")

    monkeypatch.setattr(shutil, "which", lambda name: "/usr/sbin/ip")
    monkeypatch.setattr(os, "geteuid", lambda: 0)
    monkeypatch.setattr(made, "_ip", refuse)
    reason = made.unavailable()
    assert reason is not None
    assert reason.startswith("cannot create a network namespace: ")
    assert "Operation not permitted" in reason


@pytest.mark.parametrize(
    ("value", "required"),
    [(None, False), ("", False), ("0", False), (" 0 ", False), ("1", True), ("yes", True)],
)
def test_the_variable_requires_namespaces_unless_empty_or_0(
    value: str | None, required: bool
) -> None:
    environ = {} if value is None else {netns.REQUIRE: value}
    assert netns.REQUIRE == "FLEET_REQUIRE_NETNS"
    assert netns.required(environ) is required


def test_the_variable_is_read_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FLEET_REQUIRE_NETNS", "1")
    assert netns.required()
    monkeypatch.delenv("FLEET_REQUIRE_NETNS")
    assert not netns.required()


def _not_root(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(netns, "unavailable", lambda: "network namespaces need root")


def test_without_namespaces_a_test_is_skipped_with_the_reason(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    _not_root(monkeypatch)
    with pytest.raises(pytest.skip.Exception, match=r"no network namespaces: .*need root"):
        netns.need_namespaces({})
    with pytest.raises(pytest.skip.Exception):
        netns.need_namespaces({"FLEET_REQUIRE_NETNS": "0"})


def test_without_namespaces_and_the_variable_a_test_fails_with_the_reason(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    _not_root(monkeypatch)
    with pytest.raises(pytest.fail.Exception, match=r"FLEET_REQUIRE_NETNS .*need root"):
        netns.need_namespaces({"FLEET_REQUIRE_NETNS": "1"})


def test_with_namespaces_a_test_goes_on_whatever_the_variable(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(netns, "unavailable", lambda: None)
    netns.need_namespaces({})
    netns.need_namespaces({"FLEET_REQUIRE_NETNS": "1"})


def test_ci_requires_namespaces_then_runs_make_test() -> None:
    lines = (ROOT / ".ci" / "run").read_text().splitlines()
    assert lines.index("export FLEET_REQUIRE_NETNS=1") < lines.index("make test")

"""``fleet bench transport --secure``: the TLS + ACL figures beside the plain ones, in one run.

Only that the figures are there, belong together (each ratio is of the figures printed beside
it) and come from a run that was secured; how large they are is the benchmark's business.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from lab import cli as fleet_cli
from lab.bench import pingpong, transport
from lab.bench.transport import TARGET_SECURE_P50, bench_transport

PINGPONG_FIGURES = {"samples", "payload_bytes", "rtt_ms_p50", "rtt_ms_p99"}


@pytest.mark.parametrize(("argv", "secure"), [([], False), (["--secure"], True)])
def test_the_cli_asks_for_the_secure_side_only_with_secure(
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    argv: list[str],
    secure: bool,
) -> None:
    asked: list[dict[str, object]] = []

    def fake(**kwargs: object) -> dict[str, object]:
        asked.append(kwargs)
        return {"figures": len(asked)}

    monkeypatch.setattr(transport, "bench_transport", fake)  # lab.cli imports it when run
    assert fleet_cli.cli(["bench", "transport", "--duration", "4", *argv]) == 0
    assert asked == [{"duration": 4.0, "secure": secure}]
    assert json.loads(capsys.readouterr().out) == {"figures": 1}


def test_the_echo_refuses_a_bad_robot_and_tls_without_a_member(tmp_path: Path) -> None:
    with pytest.raises(SystemExit) as exit_info:
        pingpong.cli(["--robot", "r/1"])
    assert exit_info.value.code == 2
    # Without --robot it is no member, so it cannot join a secured fleet: refused, not opened.
    assert pingpong.cli(["--tls", str(tmp_path)]) == 2


def test_echo_keys_are_the_bench_s_own_or_a_robot_agent_s() -> None:
    assert pingpong.echo_keys("f") == ("bench/f/ping", "bench/f/pong")
    assert pingpong.echo_keys("f", "r2") == ("fleet/f/mocap/frame", "fleet/f/robots/r2/cmd")


def _ratio(a: object, b: object) -> float:
    return round(float(a) / float(b), 2)  # type: ignore[arg-type]


@pytest.mark.live
def test_secure_prints_tls_acl_figures_beside_the_plain_ones() -> None:
    # As printed: what the CLI prints is this, as JSON.
    result: dict[str, Any] = json.loads(
        json.dumps(bench_transport(3.0, (3,), secure=True, samples=30))
    )
    bare, secure = result["bare_zenoh_pingpong"], result["secure"]
    clients, tls = secure["pingpong_plain_clients"], secure["pingpong_tls_acl_clients"]
    for figures in (bare, clients, tls):
        assert set(figures) == PINGPONG_FIGURES
        assert 0 < figures["samples"] <= 30  # answered: the ACL let the echo's keys through
        assert all(math.isfinite(v) and v > 0 for v in figures.values())
    assert secure["pingpong_p50_tls_vs_clients"] == _ratio(tls["rtt_ms_p50"], clients["rtt_ms_p50"])
    assert secure["pingpong_p50_clients_vs_peers"] == _ratio(
        clients["rtt_ms_p50"], bare["rtt_ms_p50"]
    )
    (plain,) = result["fleet"]
    (secured,) = secure["fleet"]
    assert "secure" not in plain
    assert secured["secure"] is True  # its report.json says the run was secured
    for run in (plain, secured):
        assert (run["agents"], run["status"]) == (3, 0)
        assert run["frames"] > 0
    ratio = _ratio(secured["latency_ms_p50"], plain["latency_ms_p50"])
    assert secured["p50_secure_vs_plain"] == ratio
    assert secured["target_1.3x_met"] is (ratio <= TARGET_SECURE_P50)
    assert secure["target_1.3x_met"] is secured["target_1.3x_met"]
    assert "1.3x" in secure["target"]

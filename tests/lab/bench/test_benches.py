"""The benchmarks that took over the tests' timing thresholds run and print every figure.

Only that each figure is there and is a time (positive, finite): what the figures are is the
benchmarks' business, never a test's (docs/runtime.md, Benchmarks).
"""

from __future__ import annotations

import json
import math

import pytest

from lab.bench import multihost
from lab.cli import cli

pytestmark = pytest.mark.live  # they start processes


def _times(figures: dict[str, float]) -> bool:
    return all(isinstance(v, int | float) and math.isfinite(v) and v >= 0 for v in figures.values())


def test_multihost_without_namespaces_exits_1_with_the_reason(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(multihost, "unavailable", lambda: "network namespaces need root")
    assert cli(["bench", "multihost"]) == 1
    out = capsys.readouterr()
    assert out.out == ""
    assert out.err == (
        "fleet bench multihost: needs Linux network namespaces (root and iproute2): "
        "network namespaces need root\n"
    )


def test_timing_prints_the_agent_sim_frame_wait_and_ticker_figures(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert cli(["bench", "timing", "--repeats", "1"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["repeats"] == 1
    assert set(result["agent"]["median"]) == {
        "start_s",
        "stale_period_ms",
        "stop_s",
        "token_gone_s",
        "killed_token_gone_s",
    }
    assert result["agent"]["runs"] == [result["agent"]["median"]]
    assert set(result["sim"]["median"]) == {"frame_period_ms", "frames"}
    assert set(result["ticker"]["median"]) == {
        "interval_ms_p50",
        "interval_ms_p99",
        "interval_ms_max",
        "behind_first_wait_ms",
        "behind_second_wait_ms",
    }
    assert _times(result["agent"]["median"])
    assert _times(result["sim"]["median"])
    assert _times(result["ticker"]["median"])
    assert result["frame_wait"]["median_ms"] >= result["frame_wait"]["timeout_ms"]  # it waited


def test_qualisys_prints_reconnect_backoff_and_stop_figures(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert cli(["bench", "qualisys", "--repeats", "1"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result["median"]) == {
        "reconnect_s",
        "close_streaming_ms",
        "backoff_overshoot_ms",
        "close_waiting_ms",
        "bridge_sigterm_s",
    }
    assert result["runs"] == [result["median"]]
    assert _times(result["median"])
    assert result["median"]["reconnect_s"] >= result["first_backoff_s"]  # it backed off first


def test_subscribers_prints_each_ways_cost_of_a_sample(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from lab.bench import subscribers

    assert subscribers.main(["--keys", "3", "--rate", "100", "--seconds", "0.5"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["keys"] == 3
    assert set(result["cpu_us_per_sample"]) == {"per_key", "wildcard", "direct"}
    assert _times(result["cpu_us_per_sample"])
    assert all(r > 0 for r in result["samples_per_s"])  # every way received samples


def test_meter_prints_the_cost_of_one_frames_metrics(capsys: pytest.CaptureFixture[str]) -> None:
    from lab.bench import meter

    assert meter.main(["--robots", "5", "--frames", "20"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert (result["robots"], result["frames"]) == (5, 20)
    assert 0.0 < result["us_per_frame_median"] <= result["us_per_frame_p90"]


def test_meter_refuses_a_team_too_small() -> None:
    from lab.bench import meter

    with pytest.raises(SystemExit) as exc:
        meter.main(["--robots", "2"])
    assert exc.value.code == 2

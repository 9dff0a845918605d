"""``fleet bench tracker``'s JSON (issue 26): its cases and their fields, run tiny. What the
times are is the benchmark's business, never a test's (docs/runtime.md, Benchmarks)."""

from __future__ import annotations

import json

import pytest

from lab.bench.tracker import TRACKER_CASES, bench_tracker
from lab.cli import cli

FIELDS = {
    "targets",
    "beams",
    "robots",
    "scan_us_p50",
    "scan_us_p99",
    "track_us_p50",
    "track_us_p99",
}


def test_the_bench_has_the_5_and_20_target_cases_with_every_field() -> None:
    assert {(5, 360), (20, 360)} <= {(n_t, beams) for n_t, beams, _ in TRACKER_CASES}
    result = bench_tracker(scans=2, cases=((3, 90, 2),))
    cases = result["cases"]
    assert isinstance(cases, list)
    (case,) = cases
    assert set(case) >= FIELDS
    assert (case["targets"], case["beams"], case["robots"], case["scans"]) == (3, 90, 2, 4)
    for name in ("scan", "track"):
        assert 0 < case[f"{name}_us_p50"] <= case[f"{name}_us_p99"]


def test_fleet_bench_tracker_prints_the_documented_json(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert cli(["bench", "tracker", "--iterations", "1"]) == 0
    cases = json.loads(capsys.readouterr().out)["cases"]
    assert [(c["targets"], c["beams"]) for c in cases] == [(5, 360), (20, 360)]
    assert all(set(c) >= FIELDS for c in cases)


def test_a_bad_scan_count_is_refused_in_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli(["bench", "tracker", "--iterations", "0"]) == 2
    assert capsys.readouterr().err.strip() == "fleet bench tracker: --iterations must be >= 1"

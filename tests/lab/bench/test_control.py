"""``fleet bench control``'s JSON: every case with the filter off and on, on frames where the
filter works. Only the shape and that the frames exercise the filter: what the times are is
the benchmark's business, never a test's (docs/runtime.md, Benchmarks)."""

from __future__ import annotations

import math

from lab.bench.control import CONTROL_CASES, bench_control


def test_every_case_runs_with_the_filter_off_and_on_where_it_has_constraints() -> None:
    result = bench_control(iterations=20)
    cases = result["cases"]
    assert isinstance(cases, list)
    assert [(c["n_r"], c["n_t"], c["safety"]) for c in cases] == [
        (n_r, n_t, safety) for n_r, n_t in CONTROL_CASES for safety in (False, True)
    ]
    assert {(7, 5), (100, 100)} <= set(CONTROL_CASES)
    for case in cases:
        assert case["calls"] == 20 * 3
        assert 0 < case["p50_us"] <= case["p99_us"]
        assert math.isfinite(case["p99_own_us"])
        filter_keys = {
            "filter_active",
            "filter_infeasible",
            "constraints_mean",
            "constraints_max",
            "filter_median_us",
        }
        if not case["safety"]:
            assert not filter_keys & set(case)
            continue
        assert filter_keys <= set(case)
        assert 0.0 <= case["filter_infeasible"] <= case["filter_active"] <= 1.0
        assert case["constraints_mean"] > 0
        assert case["constraints_max"] >= 1
    assert any(c["safety"] and c["filter_active"] > 0 for c in cases)

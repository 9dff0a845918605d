"""The lockstep evaluator on the shipped scenarios: the issue's targets, pinned numbers."""

from __future__ import annotations

from pathlib import Path

import pytest

from fleet.evaluate import control_params, evaluate
from fleet.metrics import Report
from fleet.paper import TABLE_II
from fleet.scenario import decode_scenario, load_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "deploy" / "scenarios"
PAPER_FILES = sorted(SCENARIOS.glob("paper-*.toml"))
CASES = [(p.stem, "hull") for p in PAPER_FILES] + [
    ("paper-test4", "center"),
    ("paper-test5", "center"),
]

# (e_At, e_g, e_A_settled, e_g_settled, collisions) with the default gains; regenerate and
# review the diff when the controller or the defaults change on purpose.
PINNED: dict[tuple[str, str], tuple[float, float, float, float, int]] = {
    ("paper-test1", "hull"): (0.01121, 0.06258, 0.00004, 0.00011, 0),
    ("paper-test2", "hull"): (0.01052, 0.05471, 0.00271, 0.00407, 0),
    ("paper-test3", "hull"): (0.01029, 0.06527, 0.00058, 0.00135, 0),
    ("paper-test4", "hull"): (0.00259, 0.05726, 0.00001, 0.00012, 0),
    ("paper-test4", "center"): (0.00596, 0.71392, 0.00002, 0.73510, 0),
    ("paper-test5", "hull"): (0.00323, 0.05818, 0.00084, 0.00128, 0),
    ("paper-test5", "center"): (0.00687, 0.81645, 0.00129, 0.91719, 1592),
    ("paper-test6a", "hull"): (0.01576, 0.01879, 0.00011, 0.00012, 0),
    ("paper-test6b", "hull"): (0.01635, 0.01950, 0.00060, 0.00065, 0),
    ("paper-test7", "hull"): (0.00633, 0.01092, 0.00510, 0.00464, 0),
}


@pytest.fixture(scope="module")
def reports() -> dict[tuple[str, str], Report]:
    return {
        (name, method): evaluate(
            load_scenario(SCENARIOS / f"{name}.toml", [f"control.method={method}"])
        ).report
        for name, method in CASES
    }


def test_every_paper_scenario_is_pinned() -> None:
    assert set(PINNED) == set(CASES)
    assert len(PAPER_FILES) == 8


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c[0]}-{c[1]}")
def test_table_ii_numbers_are_pinned(
    reports: dict[tuple[str, str], Report], case: tuple[str, str]
) -> None:
    r = reports[case]
    e_At, e_g, e_A_settled, e_g_settled, collisions = PINNED[case]
    got = (r.e_At, r.e_g, r.e_A_settled, r.e_g_settled)
    assert got == pytest.approx((e_At, e_g, e_A_settled, e_g_settled), rel=0.02, abs=2e-5)
    assert r.collisions == collisions


@pytest.mark.parametrize("name", [p.stem for p in PAPER_FILES])
def test_hull_method_meets_the_control_quality_targets(
    reports: dict[tuple[str, str], Report], name: str
) -> None:
    r = reports[(name, "hull")]
    assert r.e_g_settled <= 0.010
    assert r.e_A_settled <= 0.015
    assert r.e_At <= TABLE_II[(name, "hull")].e_At
    assert r.collisions == 0


@pytest.mark.parametrize("name", ["paper-test4", "paper-test5"])
def test_center_baseline_is_at_least_50x_worse_than_the_hull_method(
    reports: dict[tuple[str, str], Report], name: str
) -> None:
    assert reports[(name, "center")].e_g_settled >= 50 * reports[(name, "hull")].e_g_settled


def test_center_baseline_runs_into_the_targets_on_test5(
    reports: dict[tuple[str, str], Report],
) -> None:
    assert reports[("paper-test5", "center")].collisions > 0


def test_report_has_one_entry_per_robot(reports: dict[tuple[str, str], Report]) -> None:
    r = reports[("paper-test3", "hull")]
    assert list(r.per_robot) == [f"r{k}" for k in range(1, 8)]
    mean_of_robots = sum(p.e_g for p in r.per_robot.values()) / r.n_r
    assert mean_of_robots == pytest.approx(r.e_g)
    assert min(p.min_clearance for p in r.per_robot.values()) == pytest.approx(r.min_clearance)


SHORT = """
name = "short"
duration = 4.0
rate = 25.0
[control]
d = 1.0
[[robots]]
id = "a"
pose = [2.0, 0.0, 0.0]
[[robots]]
id = "b"
pose = [-1.0, 1.8, 1.0]
[[robots]]
id = "c"
pose = [-1.0, -1.8, -2.0]
[[targets]]
id = "t"
path = [[0.0, 0.0, 0.0], [4.0, 0.2, 0.1]]
"""


def test_evaluation_is_deterministic() -> None:
    s = decode_scenario(SHORT)
    a, b = evaluate(s), evaluate(s)
    assert a.report == b.report
    assert (a.trace.robots == b.trace.robots).all()


def test_run_has_duration_times_rate_frames_at_k_over_rate() -> None:
    ev = evaluate(decode_scenario(SHORT))
    assert ev.report.steps == 100
    assert ev.trace.times[1] == pytest.approx(0.04)
    assert ev.trace.times[-1] == pytest.approx(3.96)


def test_first_frame_is_measured_on_the_start_poses() -> None:
    ev = evaluate(decode_scenario(SHORT))
    assert ev.trace.robots[0, 0].tolist() == [2.0, 0.0, 0.0]


def test_commands_respect_the_robot_limits() -> None:
    ev = evaluate(decode_scenario(SHORT, overrides=["control.v_max=0.1", "control.w_max=0.5"]))
    assert abs(ev.trace.commands[..., 0]).max() <= 0.1
    assert abs(ev.trace.commands[..., 1]).max() <= 0.5


def test_scenario_gains_override_the_defaults() -> None:
    s = decode_scenario(SHORT, overrides=["control.kp=2.0", "control.kw=5"])
    gains = control_params(s.control).gains
    assert (gains.kp, gains.kw) == (2.0, 5.0)
    assert evaluate(s).report.gains["kp"] == 2.0

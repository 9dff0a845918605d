"""The lockstep evaluator on the shipped scenarios: the issue's targets, pinned numbers."""

from __future__ import annotations

import pytest

from fleet.config.bind import control_params
from fleet.config.loader import decode_scenario
from fleet.control.robots import BURGER
from fleet.control.unicycle import Pose, integrate
from lab.eval.evaluate import evaluate
from lab.eval.metrics import Report
from lab.eval.paper import TABLE_II
from tests.lab.eval.paper_runs import SCENARIOS, paper_report

PAPER_FILES = sorted(SCENARIOS.glob("paper-*.toml"))
CASES = [(p.stem, "hull") for p in PAPER_FILES] + [
    ("paper-test4", "center"),
    ("paper-test5", "center"),
]

# (e_At, e_g, e_A_settled, e_g_settled, collisions) with the default gains and Waffle Pi bases
# (0.01 resolution); regenerate and review the diff when the controller or the defaults change
# on purpose.
PINNED: dict[tuple[str, str], tuple[float, float, float, float, int]] = {
    ("paper-test1", "hull"): (0.01121, 0.06259, 0.00008, 0.00013, 0),
    ("paper-test2", "hull"): (0.01072, 0.05487, 0.00295, 0.00431, 0),
    ("paper-test3", "hull"): (0.01033, 0.06534, 0.00071, 0.00146, 0),
    ("paper-test4", "hull"): (0.00261, 0.05733, 0.00005, 0.00020, 0),
    ("paper-test4", "center"): (0.00595, 0.71274, 0.00010, 0.73327, 0),
    ("paper-test5", "hull"): (0.00328, 0.05834, 0.00091, 0.00150, 0),
    ("paper-test5", "center"): (0.00683, 0.81434, 0.00120, 0.91378, 1574),
    ("paper-test6a", "hull"): (0.01587, 0.01896, 0.00018, 0.00023, 0),
    ("paper-test6b", "hull"): (0.01656, 0.01980, 0.00076, 0.00090, 0),
    ("paper-test7", "hull"): (0.00643, 0.01075, 0.00595, 0.00496, 0),
}


@pytest.fixture(scope="module")
def reports() -> dict[tuple[str, str], Report]:
    return {case: paper_report(*case) for case in CASES}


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


# The center baseline against Table II's published e_g (0.7127 m on Test 4, 0.8165 m on Test 5).
# The paper publishes neither its robots' start poses nor the targets' exact trajectories, and
# e_g is a whole-run mean that includes the approach from wherever the robots start, so our
# scenario files can only approximate its runs. Measured: 0.71274 against 0.7127 (+0.01 %) and
# 0.81434 against 0.8165 (-0.26 %); 1 % relative is about four times the worst gap. What it
# catches: the baseline's e_g is set by its geometry (robots on a circle of center_radius about
# the hull center, goals at d from the hull), so the hull method (e_g about 0.06 m) or a wrong
# center fails by far, and a center_radius 1 cm off moves e_g by about 1.2 % (Test 4, either
# way). The gains move it less (kp = 2 or ki = 0: 0.1 to 1 %), so a retune alone may pass.
CENTER_E_G_REL = 0.01


@pytest.mark.parametrize("name", ["paper-test4", "paper-test5"])
def test_center_baseline_e_g_matches_table_ii(
    reports: dict[tuple[str, str], Report], name: str
) -> None:
    published = TABLE_II[(name, "center")].e_g
    assert reports[(name, "center")].e_g == pytest.approx(published, rel=CENTER_E_G_REL)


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


def test_each_robot_moves_by_what_its_base_runs_of_its_command() -> None:
    s = decode_scenario(SHORT.replace('id = "b"', 'id = "b"\nmodel = "burger"'))
    ev = evaluate(s)
    dt = 1.0 / s.rate
    quantized = 0
    for k in range(ev.report.steps - 1):
        for i, robot in enumerate(s.robots):
            v, w = (float(c) for c in ev.trace.commands[k, i])
            executed = robot.spec.executed(v, w)
            quantized += executed != (v, w)
            expected = integrate(Pose(*ev.trace.robots[k, i].tolist()), *executed, dt)
            assert ev.trace.robots[k + 1, i].tolist() == pytest.approx(list(expected), abs=1e-12)
    assert quantized > 0  # the commands are not already on the 0.01 grid
    # the burger's agent saturates at the lower of [control]'s and its own limits
    assert abs(ev.trace.commands[:, 1, 0]).max() <= BURGER.v_max
    assert control_params(s.control, BURGER).v_max == BURGER.v_max
    assert control_params(s.control, BURGER).w_max == s.control.w_max


def test_scenario_gains_override_the_defaults() -> None:
    s = decode_scenario(SHORT, overrides=["control.kp=2.0", "control.kw=5"])
    gains = control_params(s.control).gains
    assert (gains.kp, gains.kw) == (2.0, 5.0)
    assert evaluate(s).report.gains["kp"] == 2.0

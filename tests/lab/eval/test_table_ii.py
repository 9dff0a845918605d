"""The hull method's whole-run e_g against the paper's Table II, by checks that do not start
from the code's own output (``test_evaluate.py`` pins that output; these say what it means).

- **The metric is eq. 29.** e_g recomputed from the run's positions with the paper's
  definitions and nothing of ``fleet``: the hull from scipy (Qhull), q_c the mean of its
  vertices, g_i where the ray from q_c through the robot leaves it (scipy's facet planes),
  then the mean over robots of each robot's mean over all frames of | ||q_ri - g_i|| - d |.
- **Why ours is above the paper's there** (1.7 to 12 times; docs/control.md, "Table II's
  whole-run e_g"): e_g is a whole-run mean, so it carries the approach from the start poses,
  which the paper does not publish. A robot that drove straight at a goal standing still, at
  v_max from the first frame, would still have | ||q - g|| - d | >= delta - v_max t (delta its
  error at t = 0), an e_g of at least mean(delta^2) / (2 v_max T) over a run of T s: from our
  files' start poses that floor alone is above the paper's e_g on Tests 1 to 6B (1.7 to 8
  times), so no controller at the Waffle Pi's 0.26 m/s gets near the paper's figure from them
  (the goals move with the targets, which the floor leaves out; ours is 1.3 to 1.5 times it).
  Test 7's floor is below the paper's (its robots start 0.31 m off on average).
- **Started on the distance, ours is within the paper's.** The same runs with each robot
  started d beyond its g_i on its own ray (the approach taken out, nothing else changed):
  whole-run e_g 0.10 to 0.20 times the paper's on the simulated Tests 1 to 5, 0.52 to 1.73
  times on the real-robot Tests 6A, 6B and 7. The bound, 2 times the paper's, is the worst
  measured (1.73, Test 6A) with room for a retune; every goal 1 cm farther out (s_i's d + 0.01
  m in ``hull_scale``) fails it on Test 6A, whose published e_g is 0.0016 m.
"""

from __future__ import annotations

import msgspec
import numpy as np
import pytest
from scipy.spatial import ConvexHull

from fleet.config.loader import load_scenario
from fleet.config.schema import Scenario
from fleet.control.types import FloatArray
from lab.eval.evaluate import evaluate
from lab.eval.metrics import Report
from lab.eval.paper import TABLE_II
from tests.lab.eval.paper_runs import SCENARIOS, paper_run

DOC = SCENARIOS.parents[1] / "docs" / "control.md"
DOC_HEADING = "### Table II's whole-run e_g"
HULL = sorted(name for name, method in TABLE_II if method == "hull")
STARTED_ON_THE_DISTANCE_BOUND = 2.0  # x the paper's e_g; worst measured 1.73 (Test 6A)
# Where the full-speed approach from our start poses alone costs more than the paper's e_g.
FLOOR_ABOVE_THE_PAPERS = {name for name in HULL if name != "paper-test7"}


def exit_points(targets: FloatArray, robots: FloatArray) -> tuple[FloatArray, FloatArray]:
    """q_c and each robot's g_i, (n_r, 2): where the ray from q_c (the mean of the targets' hull
    vertices) through the robot leaves the hull. Qhull's facets are the half-planes
    ``n . x + b <= 0``; along ``q_c + t u`` the first facet ahead is reached at
    ``t = -(n . q_c + b) / (n . u)``."""
    hull = ConvexHull(targets)
    center = targets[hull.vertices].mean(axis=0)
    normals, offsets = hull.equations[:, :2], hull.equations[:, 2]
    u = robots - center  # (n_r, 2)
    ahead = u @ normals.T  # (n_r, facets)
    inside = -(normals @ center + offsets)  # (facets,) > 0: q_c is inside every facet
    with np.errstate(divide="ignore"):
        t = np.where(ahead > 0, inside / ahead, np.inf).min(axis=1)
    return center, center + t[:, None] * u


def g_errors(robots: FloatArray, targets: FloatArray, d: float) -> FloatArray:
    """| ||q_ri(m) - g_i(m)|| - d |, (steps, n_r), the summand of eq. 29."""
    out = np.empty(robots.shape[:2])
    for m in range(len(robots)):
        _, g = exit_points(targets[m], robots[m])
        out[m] = np.abs(np.linalg.norm(robots[m] - g, axis=1) - d)
    return out


def scenario(name: str) -> Scenario:
    overrides = ["control.method=hull", "safety.enabled=false"]  # as paper_run's
    return load_scenario(SCENARIOS / f"{name}.toml", overrides)


def approach_floor(s: Scenario, start_error: FloatArray) -> float:
    """The least whole-run e_g of robots that start ``start_error`` (n_r,) off and close it at
    ``v_max`` from the first frame: per robot the mean over the run of max(0, delta - v t)."""
    v, duration = s.control.v_max, s.duration
    reach = np.minimum(start_error, v * duration)  # what the run's time allows to close
    area = reach * (start_error - reach / 2.0)  # the integral of max(delta - v t, 0) over T
    return float(np.mean(area / v) / duration)


@pytest.fixture(scope="module")
def errors() -> dict[str, FloatArray]:
    return {
        name: g_errors(run.robots, run.targets, run.report.d)
        for name in HULL
        for run in [paper_run(name, "hull")]
    }


@pytest.mark.parametrize("name", HULL)
def test_the_reported_e_g_is_eq_29_of_the_run(name: str, errors: dict[str, FloatArray]) -> None:
    report = paper_run(name, "hull").report
    err = errors[name]
    assert err.shape == (report.steps, report.n_r)
    per_robot = err.mean(axis=0)  # (1/n) sum over m, for each robot
    assert report.e_g == pytest.approx(per_robot.mean(), rel=1e-9)  # (1/n_r) sum over i
    assert [r.e_g for r in report.per_robot.values()] == pytest.approx(per_robot, rel=1e-9)
    settled = err[(report.steps + 1) // 2 :]  # frames k >= steps / 2
    assert report.e_g_settled == pytest.approx(settled.mean(), rel=1e-9, abs=1e-12)


def test_the_ray_exit_is_where_the_paper_puts_g() -> None:
    """A unit square about the origin: straight out through an edge, and through a corner."""
    square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0], [0.2, 0.1]])
    center, g = exit_points(square, np.array([[3.0, 0.0], [0.0, -0.5], [2.0, 2.0]]))
    assert center.tolist() == [0.0, 0.0]  # the vertices' mean: the inner point is none
    assert g == pytest.approx(np.array([[1.0, 0.0], [0.0, -1.0], [1.0, 1.0]]))


@pytest.mark.parametrize("name", HULL)
def test_the_approach_from_our_start_poses_explains_the_gap(
    name: str, errors: dict[str, FloatArray]
) -> None:
    s, report = scenario(name), paper_run(name, "hull").report
    floor = approach_floor(s, errors[name][0])
    assert report.e_g >= floor  # no run beats a straight full-speed approach (ours: 1.3-4.5x)
    assert (floor > TABLE_II[(name, "hull")].e_g) == (name in FLOOR_ABOVE_THE_PAPERS), floor


def started_on_the_distance(s: Scenario) -> Scenario:
    """``s`` with each robot moved to d beyond its g_i at t = 0 along its own ray from q_c,
    its heading kept."""
    first = paper_run(s.name, "hull")
    center, g = exit_points(first.targets[0], first.robots[0])
    ray = first.robots[0] - center
    start = g + s.control.d * ray / np.linalg.norm(ray, axis=1)[:, None]
    robots = tuple(
        msgspec.structs.replace(r, pose=(float(x), float(y), r.pose[2]))
        for r, (x, y) in zip(s.robots, start, strict=True)
    )
    return msgspec.structs.replace(s, robots=robots)


@pytest.fixture(scope="module")
def on_the_distance() -> dict[str, Report]:
    return {name: evaluate(started_on_the_distance(scenario(name))).report for name in HULL}


@pytest.mark.parametrize("name", HULL)
def test_started_on_the_distance_our_whole_run_e_g_is_within_the_papers(
    name: str, on_the_distance: dict[str, Report]
) -> None:
    report = on_the_distance[name]
    published = TABLE_II[(name, "hull")].e_g
    assert report.e_g <= STARTED_ON_THE_DISTANCE_BOUND * published


def test_started_on_the_distance_no_robot_has_an_approach_left() -> None:
    s = started_on_the_distance(scenario("paper-test1"))
    run = evaluate(msgspec.structs.replace(s, duration=0.1))
    assert run.record.g_error[0] == pytest.approx(np.zeros(len(s.robots)), abs=1e-9)
    assert [r.pose[2] for r in s.robots] == [r.pose[2] for r in scenario("paper-test1").robots]


def doc_rows() -> dict[str, list[str]]:
    """The rows of docs/control.md's table under "Table II's whole-run e_g", by test."""
    text = DOC.read_text()
    section = text[text.index(DOC_HEADING) :]
    section = section[: section.index("\n## ")]
    rows = [line.strip("|").split("|") for line in section.splitlines() if line.startswith("| ")]
    return {cells[0].strip(): [c.strip() for c in cells[1:]] for cells in rows[1:]}


def test_the_docs_table_is_a_fresh_run(
    errors: dict[str, FloatArray], on_the_distance: dict[str, Report]
) -> None:
    """Every figure docs/control.md prints, to the precision it prints it with."""
    want = {}
    for name in HULL:
        row, report = TABLE_II[(name, "hull")], paper_run(name, "hull").report
        start = errors[name][0]
        floor = approach_floor(scenario(name), start)
        on = on_the_distance[name].e_g
        want[row.test] = [
            f"{row.e_g:.4f}",
            f"{report.e_g:.4f}",
            f"{report.e_g / row.e_g:.1f}",
            f"{report.e_g_settled:.4f}",
            f"{start.mean():.2f} ({start.max():.2f})",
            f"{floor:.4f}",
            f"{floor / row.e_g:.1f}",
            f"{on:.4f}",
            f"{on / row.e_g:.2f}",
        ]
    assert doc_rows() == want

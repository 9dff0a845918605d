"""Re-formation in lockstep (issue 12): ``[[dropouts]]``, the metrics against the active set's
reference, and report.json's ``reformation`` on reform-test3, pinned."""

from __future__ import annotations

import functools
import math
import re

import msgspec
import numpy as np
import pytest

from fleet.config.loader import decode_scenario, load_scenario
from fleet.control.formation import active_reference, reference_positions
from lab.cli import format_header, format_reformation
from lab.eval.evaluate import Evaluation, evaluate
from lab.eval.metrics import FrameMeter, Report
from tests.lab.eval.paper_runs import SCENARIOS
from tests.lab.eval.test_quoted_figures import HEADER, ROOT, half_unit, parse_row

REFORM = SCENARIOS / "reform-test3.toml"
OUT = 2  # r3's index: out of the active set from 20 s to 40 s
RATE = 50.0
TARGET_S = 15.0  # the bound on the time to re-form
HEADER_INDEX = {
    "e_At": HEADER.index("e_At"),
    "e_g": HEADER.index("e_g"),
    "e_A_settled": HEADER.index("e_A set"),
    "e_g_settled": HEADER.index("e_g set"),
    "e_c_settled": HEADER.index("e_c set"),
}

# (t, max_goal_jump_m, reform_s, contacts) of each change, filter on (the default) and off;
# regenerate and review (and docs/control.md, Re-formation) when the controller changes.
PINNED = {
    True: [(20.0, 0.7254, 5.82, 0), (40.0, 0.8750, 3.18, 0)],
    False: [(20.0, 0.7254, 5.82, 96), (40.0, 0.9093, 3.48, 7)],
}


@functools.cache
def reform_run(safety: bool) -> Evaluation:
    return evaluate(load_scenario(REFORM, [f"safety.enabled={str(safety).lower()}"]))


@functools.cache
def paper_run(safety: bool) -> Evaluation:
    path = SCENARIOS / "paper-test3.toml"
    return evaluate(load_scenario(path, [f"safety.enabled={str(safety).lower()}"]))


def figures(report: Report) -> list[tuple[float, float, float | None, int]]:
    return [(r.t, r.max_goal_jump_m, r.reform_s, r.contacts) for r in report.reformation]


@pytest.mark.parametrize("safety", [True, False], ids=["filter", "nofilter"])
def test_the_reformation_figures_are_pinned(safety: bool) -> None:
    got = figures(reform_run(safety).report)
    assert len(got) == len(PINNED[safety])
    for (t, jump, reform, contacts), want in zip(got, PINNED[safety], strict=True):
        assert (t, contacts) == (want[0], want[3])
        assert jump == pytest.approx(want[1], abs=2e-3)
        assert reform == pytest.approx(want[2], abs=0.1)


def test_the_six_then_the_seven_re_form_within_15_s_without_contact() -> None:
    """The issue's target, with the filter on: r3 out at 20 s, back at 40 s."""
    changes = reform_run(True).report.reformation
    ids = [f"r{k}" for k in range(1, 8)]
    assert [c.active for c in changes] == [[i for i in ids if i != "r3"], ids]
    for c in changes:
        assert c.reform_s is not None
        assert c.reform_s <= TARGET_S
        assert c.contacts == 0
    assert reform_run(True).report.robot_contacts == 0


def test_without_the_filter_the_papers_law_runs_into_the_stopped_robot() -> None:
    report = reform_run(False).report
    assert report.reformation[0].contacts > 0
    assert report.robot_contacts > 0


@pytest.mark.parametrize("safety", [True, False], ids=["filter", "nofilter"])
def test_until_the_dropout_the_run_is_paper_test3_bit_for_bit(safety: bool) -> None:
    k = int(20.0 * RATE)  # the first frame without r3: its poses are still the paper's
    reform, paper = reform_run(safety).trace, paper_run(safety).trace
    assert np.array_equal(reform.robots[: k + 1], paper.robots[: k + 1])
    assert not np.array_equal(reform.robots[k + 1], paper.robots[k + 1])


def test_the_dropped_robot_stands_still_with_a_zero_command_and_no_goal() -> None:
    ev = reform_run(True)
    start, end = int(20.0 * RATE), int(40.0 * RATE)
    out = ev.trace.robots[start : end + 1, OUT]
    assert np.array_equal(out, np.broadcast_to(out[0], out.shape))
    assert not ev.trace.commands[start:end, OUT].any()
    assert ev.trace.commands[end, OUT].any()
    assert np.isnan(ev.record.g_error[start:end, OUT]).all()
    assert not np.isnan(ev.record.g_error[:start]).any()
    assert not np.isnan(ev.record.g_error[end:]).any()


def test_the_goal_jump_is_near_the_formation_bound() -> None:
    """In formation, one robot leaving or coming back turns each goal about q_c by at most
    pi (k - 1) / (n k) = 5 pi / 42 for 7 and 6: a jump of 2 d_ic sin(5 pi / 84). The run's
    robots are not exactly in formation (r3 comes back off the middle of its gap): within 10 %."""
    ev = reform_run(True)
    for change in ev.report.reformation:
        k = round(change.t * RATE)
        d_ic = max(
            math.dist(r.desired, r.center) for i, r in enumerate(ev.trace.steps[k - 1]) if i != OUT
        )
        bound = 2.0 * d_ic * math.sin(5.0 * math.pi / 84.0)
        assert 0.5 * bound < change.max_goal_jump_m <= 1.1 * bound


def test_e_a_is_taken_against_the_active_sets_reference() -> None:
    """Six robots in the 6-robot formation and a seventh anywhere: e_A is 0 against the active
    set's reference, not against the 7-robot one."""
    n, d0 = 7, 1.0
    active = tuple(k != OUT for k in range(n))
    six = 2.0 * active_reference(active, d0)
    robots = np.zeros((n, 3))
    robots[[k for k in range(n) if active[k]], :2] = six
    robots[OUT, :2] = (4.0, -3.0)
    meter = FrameMeter(reference_positions(n, d0), 1.5, d0=d0)
    targets = np.zeros((1, 2))
    with_set = meter(robots, targets, active=active)
    assert with_set.e_A == pytest.approx(0.0, abs=1e-12)
    assert math.isnan(with_set.g_error[OUT])
    assert math.isnan(with_set.clearance[OUT])
    assert meter(robots, targets).e_A > 0.1
    alone = meter(robots, targets, active=tuple(k == OUT for k in range(n)))
    assert (alone.e_A, alone.e_Amax) == (0.0, 0.0)


def test_a_change_that_never_re_forms_reports_none() -> None:
    """Dropped 0.5 s before the end: no frame of the new set reaches e_A <= 0.02."""
    text = REFORM.read_text(encoding="utf-8").replace("start = 20.0\nend = 40.0", "start = 59.5")
    ev = evaluate(decode_scenario(text))
    (change,) = ev.report.reformation
    assert change.t == 59.5
    assert change.reform_s is None


def test_the_report_json_has_one_entry_per_change() -> None:
    report = reform_run(True).report
    data = msgspec.json.decode(msgspec.json.encode(report))
    entries = data["reformation"]
    assert [sorted(e) for e in entries] == [
        ["active", "contacts", "max_goal_jump_m", "reform_s", "t"]
    ] * 2
    assert [e["t"] for e in entries] == [20.0, 40.0]
    assert paper_run(True).report.reformation == []


def test_fleet_eval_prints_a_line_per_change() -> None:
    lines = format_reformation(reform_run(True).report)
    assert len(lines) == 2
    assert "t = 20.00 s: active r1 r2 r4 r5 r6 r7 (6 of 7)" in lines[0]
    assert "max goal jump 0.725 m" in lines[0]
    assert "after 5.82 s, 0 contact frames" in lines[0]


# ---------------------------------------------------------------------------------------------
# docs/control.md quotes the run: its block is fleet eval's output, to the printed precision.

LINE = re.compile(
    r"t = (?P<t>[\d.]+) s: active (?P<ids>[\w ]+) \((?P<k>\d+) of (?P<n>\d+)\), "
    r"max goal jump (?P<jump>[\d.]+) m, e_A <= 0.02 rad (?:after (?P<reform>[\d.]+) s|never), "
    r"(?P<contacts>\d+) contact frames"
)


def quoted_block() -> list[str]:
    text = (ROOT / "docs" / "control.md").read_text(encoding="utf-8")
    blocks = re.findall(r"^```[^\n]*\n(.*?)^```", text, flags=re.M | re.S)
    quoted = [b for b in blocks if "reform-test3 t = " in b]
    assert len(quoted) == 1, "docs/control.md has one block of fleet eval on reform-test3"
    return [line for line in quoted[0].splitlines() if line.strip()]


def test_the_docs_quote_the_reformation_run() -> None:
    lines = quoted_block()
    assert lines[0].split() == format_header().split()
    rows = [line for line in lines[1:] if " t = " not in line]
    changes = [LINE.search(line) for line in lines[1:] if " t = " in line]
    assert [parse_row(tuple(r.split())).filter for r in rows] == ["off", "on"]
    assert len(changes) == 4
    for n, safety in enumerate((False, True)):
        report = reform_run(safety).report
        row = parse_row(tuple(rows[n].split()))
        for name in ("e_At", "e_g", "e_A_settled", "e_g_settled", "e_c_settled"):
            printed = rows[n].split()[HEADER_INDEX[name]]
            assert getattr(row, name) == pytest.approx(
                getattr(report, name), abs=half_unit(printed) + 1e-12
            ), name
        touch = (
            report.target_contacts
            + report.robot_contacts
            + report.arena_violations
            + report.obstacle_contacts
        )
        assert row.touch == touch
        for m, change in enumerate(report.reformation):
            got = changes[2 * n + m]
            assert got is not None
            assert float(got["t"]) == change.t
            assert got["ids"].split() == change.active
            assert float(got["jump"]) == pytest.approx(
                change.max_goal_jump_m, abs=half_unit(got["jump"]) + 1e-12
            )
            assert change.reform_s is not None
            assert float(got["reform"]) == pytest.approx(
                change.reform_s, abs=half_unit(got["reform"]) + 1e-12
            )
            assert int(got["contacts"]) == change.contacts

"""Issue 11's targets, measured in lockstep on every scenario the project ships.

- ``method = "clearance"`` with the filter on: no contact of any kind, settled e_c <= 0.01 m,
  settled e_A <= 0.015 rad, settled clearance >= 0.95 d (every shipped arena leaves room); with
  ``[[dropouts]]``, re-formed within 15 s after each change instead of the last two.
- The paper's eight with the paper's law and the filter on: settled e_g <= 0.010 m, settled
  e_A <= 0.015 rad, no contact: the filter costs the paper's scenarios nothing.
- The new scenarios with the paper's law: contacts without the filter, none with it.
- The paper's eight as written: the filter and its rules change nothing, bit for bit (issue 23).
"""

from __future__ import annotations

import numpy as np
import pytest

from fleet.config.loader import load_scenario
from lab.eval.evaluate import evaluate
from lab.eval.metrics import Report
from tests.lab.eval.paper_runs import SCENARIOS, paper_report

ALL = sorted(p.stem for p in SCENARIOS.glob("*.toml"))
PAPER = [name for name in ALL if name.startswith("paper-")]
NEW = ["line-crowd", "pair-split", "start-among", "lab-room", "pillar", "big-team"]
# Where the paper's law, without the filter, runs robots into the targets.
UNSAFE_WITHOUT = ["line-crowd", "pair-split", "start-among"]


def _contacts(r: Report) -> tuple[int, int, int, int]:
    return (r.target_contacts, r.robot_contacts, r.arena_violations, r.obstacle_contacts)


def test_the_new_scenarios_are_shipped() -> None:
    assert set(NEW) <= set(ALL)


@pytest.mark.parametrize("name", ALL)
def test_clearance_with_the_filter_is_safe_and_at_true_distance_d(name: str) -> None:
    r = paper_report(name, "clearance", safety=True)
    assert r.safety
    assert _contacts(r) == (0, 0, 0, 0)
    assert r.e_c_settled <= 0.010
    if r.reformation:
        # A robot drops out and comes back (reform-test3): it returns from where it stopped,
        # 1.3 m from the hull that moved on, and the settled half holds the re-formation. The
        # issue's targets for it instead: re-formed within 15 s after each change.
        assert all(c.reform_s is not None and c.reform_s <= 15.0 for c in r.reformation)
        return
    assert r.e_A_settled <= 0.015
    assert r.min_clearance_settled >= 0.95 * r.d


@pytest.mark.parametrize("name", PAPER)
def test_the_papers_law_with_the_filter_keeps_its_quality_on_the_papers_scenarios(
    name: str,
) -> None:
    r = paper_report(name, "hull", safety=True)
    assert _contacts(r) == (0, 0, 0, 0)
    assert r.e_g_settled <= 0.010
    assert r.e_A_settled <= 0.015


@pytest.mark.parametrize("name", NEW)
def test_the_filter_keeps_the_papers_law_safe_on_the_new_scenarios(name: str) -> None:
    assert _contacts(paper_report(name, "hull", safety=True)) == (0, 0, 0, 0)


@pytest.mark.parametrize("name", UNSAFE_WITHOUT)
def test_without_the_filter_the_papers_law_touches_targets_on_these_groups(name: str) -> None:
    r = paper_report(name, "hull", safety=False)
    assert not r.safety
    assert r.target_contacts > 100
    assert r.filter_active == 0.0


@pytest.mark.parametrize("name", PAPER)
def test_on_the_papers_eight_as_written_the_filter_changes_nothing_bit_for_bit(name: str) -> None:
    # Table II's runs: each file as it is (hull, listed), with and without the filter. Neither
    # the filter nor its rules (the right-hand turn, going around the group) may act.
    on = evaluate(load_scenario(SCENARIOS / f"{name}.toml", ["safety.enabled=true"]))
    off = evaluate(load_scenario(SCENARIOS / f"{name}.toml", ["safety.enabled=false"]))
    assert on.report.filter_active == 0.0
    assert not any(s.standoff or s.around for frame in on.trace.steps for s in frame)
    assert np.array_equal(on.trace.robots, off.trace.robots)
    assert np.array_equal(on.trace.commands, off.trace.commands)

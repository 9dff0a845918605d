"""``fleet bench groups`` (lab.bench.groups): the runs it makes, its per-configuration
figures from the runs' rows, and one random group run in-process in every configuration."""

from __future__ import annotations

from typing import Any

import pytest

from fleet.config.loader import decode_scenario
from lab.bench import groups as bench
from lab.cli import cli
from lab.eval.evaluate import evaluate
from lab.eval.groups import random_group, scenario_text


def _row(scenario: str, **figures: Any) -> dict[str, Any]:
    row: dict[str, Any] = {
        "set": "random",
        "order": "angular",
        "method": "hull",
        "scenario": scenario,
        **dict.fromkeys(bench.CONTACT_FIELDS, 0),
        "min_robot_target_distance": 1.0,
        "min_robot_distance": 1.0,
        "e_g_settled": 0.0,
        "filter_infeasible": 0,
        "filter_slack_max": None,
        "stuck_robots": None,
        "stuck_s_max": None,
        "wall_s": 1.0,
    }
    row.update(figures)
    return row


def test_every_configuration_runs_every_shipped_file_and_every_group() -> None:
    todo = bench.tasks(seed=4, count=3)
    shipped = sorted(bench.SHIPPED.glob("*.toml"))
    assert len(shipped) >= 18
    assert len(todo) == 4 * (len(shipped) + 3)
    for order, method in bench.CONFIGURATIONS:
        mine = [t for t in todo if (t.order, t.method) == (order, method)]
        assert sorted(str(t.path) for t in mine if t.kind == "shipped") == [str(p) for p in shipped]
        assert [(t.seed, t.number) for t in mine if t.kind == "random"] == [(4, 0), (4, 1), (4, 2)]
    assert set(bench.CONFIGURATIONS) == {
        (o, m) for o in ("angular", "listed") for m in ("hull", "clearance")
    }


def test_a_sets_figures_count_contacts_of_every_kind_and_take_the_worst_distances() -> None:
    rows = [
        _row("a", target_contacts=5, min_robot_target_distance=0.3),
        _row("b", robot_contacts=2, min_robot_distance=0.4),
        _row("c", arena_violations=1),
        _row("d", obstacle_contacts=3),
        _row("e", filter_infeasible=7),
    ]
    s = bench.summarize_rows(rows)
    assert s["groups"] == 5
    assert s["groups_with_contact"] == 4
    assert s["contacts_in"] == ["a", "b", "c", "d"]
    assert s["contact_frames"] == {
        "target_contacts": 5,
        "robot_contacts": 2,
        "arena_violations": 1,
        "obstacle_contacts": 3,
    }
    assert (s["min_robot_target_distance"], s["min_robot_target_distance_in"]) == (0.3, "a")
    assert (s["min_robot_distance"], s["min_robot_distance_in"]) == (0.4, "b")
    assert s["filter_infeasible"] == 7


def test_the_stuck_figures_are_null_without_them_in_the_reports_and_summed_with() -> None:
    absent = bench.summarize_rows([_row("a"), _row("b")])
    assert (absent["stuck_robots"], absent["groups_stuck"], absent["stuck_s_max"]) == (
        None,
        None,
        None,
    )
    assert absent["filter_slack_max"] is None
    present = bench.summarize_rows(
        [
            _row("a", stuck_robots=0, stuck_s_max=0.0, filter_slack_max=0.0),
            _row("b", stuck_robots=2, stuck_s_max=12.5, filter_slack_max=0.03),
            _row("c", stuck_robots=1, stuck_s_max=11.0, filter_slack_max=0.01),
        ]
    )
    assert (present["stuck_robots"], present["groups_stuck"], present["stuck_s_max"]) == (
        3,
        2,
        12.5,
    )
    assert present["stuck_in"] == ["b", "c"]
    assert present["filter_slack_max"] == 0.03


def test_one_group_in_every_configuration_in_process() -> None:
    result = bench.bench_groups(count=1, seed=5, workers=1, shipped=[])
    assert (result["runs"], result["count"], result["shipped"]) == (4, 1, 0)
    configs = result["configurations"]
    assert [(c["order"], c["method"]) for c in configs] == list(bench.CONFIGURATIONS)
    for c in configs:
        assert c["shipped"] == {"groups": 0}
        assert c["random"]["groups"] == 1
    # the listed/hull figures are those of the group's own lockstep run, overridden so
    group = random_group(5, 0)
    scenario = decode_scenario(
        scenario_text(group),
        overrides=["control.method=hull", "control.order=listed", "safety.enabled=true"],
    )
    report = evaluate(scenario).report
    listed_hull = configs[bench.CONFIGURATIONS.index(("listed", "hull"))]["random"]
    assert listed_hull["min_robot_distance"] == report.min_robot_distance
    assert listed_hull["min_robot_target_distance"] == report.min_robot_target_distance
    assert listed_hull["filter_infeasible"] == report.filter_infeasible
    assert listed_hull["groups_with_contact"] == int(
        report.target_contacts
        + report.robot_contacts
        + report.arena_violations
        + report.obstacle_contacts
        > 0
    )


def test_bad_workers_or_count_are_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli(["bench", "groups", "--count", "-1"]) == 2
    assert capsys.readouterr().err == "fleet bench groups: --count must be >= 0\n"
    with pytest.raises(SystemExit):
        cli(["bench", "groups", "--workers", "3"])
    with pytest.raises(ValueError, match="workers must be 1 to 2"):
        bench.bench_groups(count=1, workers=3)

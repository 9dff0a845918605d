"""``fleet bench transport --cases``: what a case list means, its refusals, and that the CLI
hands the cases to the bench; ``fleet up --agents-per-process`` with ``--secure`` refused.
Nothing here starts a process."""

from __future__ import annotations

import json

import pytest

from fleet.node import realtime
from lab import cli as fleet_cli
from lab.bench import transport
from lab.bench.transport import Case, hosted_k, parse_cases


def test_a_case_without_k_runs_hosted_and_then_one_per_process() -> None:
    assert parse_cases("7x50, 50x100k25,1x50") == [
        Case(7, 50.0, hosted_k(7)),
        Case(7, 50.0, 1),
        Case(50, 100.0, 25),
        Case(1, 50.0, 1),
    ]
    assert [hosted_k(n) for n in (7, 20, 50)] == [4, 10, 25]


def test_all_is_the_issues_matrix_and_the_single_agent() -> None:
    cases = parse_cases("all")
    assert cases[0] == Case(1, 50.0, 1)
    grid = {(c.agents, c.rate) for c in cases[1:]}
    assert grid == {(n, r) for n in (7, 20, 50) for r in (50.0, 100.0)}
    for n, r in grid:
        assert {c.per_process for c in cases if (c.agents, c.rate) == (n, r)} == {1, hosted_k(n)}


@pytest.mark.parametrize("text", ["", "7", "7x", "ax50", "2x50", "7x50k8", "7x50k0", "7x0"])
def test_a_bad_case_is_refused_naming_it(text: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ValueError, match="--cases"):
        parse_cases(text)
    assert fleet_cli.cli(["bench", "transport", "--cases", text]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fleet bench transport: --cases")
    assert len(err.strip().splitlines()) == 1


def test_the_cli_hands_the_cases_to_the_bench(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    asked: list[dict[str, object]] = []

    def fake(**kwargs: object) -> dict[str, object]:
        asked.append(kwargs)
        return {"cases": []}

    monkeypatch.setattr(transport, "bench_transport", fake)  # lab.cli imports it when run
    argv = ["bench", "transport", "--duration", "4", "--cases", "20x100k5"]
    assert fleet_cli.cli(argv) == 0
    assert asked == [
        {"duration": 4.0, "secure": False, "cases": [Case(20, 100.0, 5)], "realtime": None}
    ]
    assert json.loads(capsys.readouterr().out) == {"cases": []}
    monkeypatch.setattr(realtime, "refusal", lambda prio: None)
    assert fleet_cli.cli([*argv, "--realtime", "10"]) == 0
    assert asked[-1]["realtime"] == 10
    monkeypatch.setattr(realtime, "refusal", lambda prio: "not here")
    assert fleet_cli.cli([*argv, "--realtime", "10"]) == 2
    assert capsys.readouterr().err == "fleet bench transport: --realtime 10: not here\n"
    assert len(asked) == 2


def test_fleet_up_refuses_hosting_with_secure(capsys: pytest.CaptureFixture[str]) -> None:
    code = fleet_cli.cli(["up", "x.toml", "--agents-per-process", "2", "--secure"])
    err = capsys.readouterr().err
    assert code == 2
    assert "--agents-per-process > 1 with --secure" in err
    assert len(err.strip().splitlines()) == 1

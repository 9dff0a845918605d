"""The figures the README and the docs quote, against the pins and a fresh lockstep run.

The README's Table II block is the output of ``fleet eval`` pasted in; ``docs/runtime.md``
quotes the lockstep figure its live measurements compare with. Each number is compared with
the pin in ``test_evaluate.py`` (imported, not copied) where one exists, else with the scenario
file, Table II or a fresh lockstep evaluation, to the precision the document prints it with, so
the docs cannot drift from the code again: change the controller, regenerate the pins, and this
fails until the docs are regenerated too.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import NamedTuple

import pytest

from fleet.config.loader import load_scenario
from lab.eval.paper import TABLE_II
from tests.lab.eval.paper_runs import SCENARIOS, paper_report
from tests.lab.eval.test_evaluate import CASES, PINNED

ROOT = Path(__file__).resolve().parents[3]
README = ROOT / "README.md"
DOCS = ROOT / "docs"

HEADER = [
    "scenario",
    "method",
    "filter",
    "n_t",
    "n_r",
    "d",
    "e_At",
    "paper",
    "e_g",
    "paper",
    "e_A set",
    "e_g set",
    "clear",
    "coll",
    "e_c set",
    "touch",
]


class Row(NamedTuple):
    scenario: str
    method: str
    filter: str
    n_t: int
    n_r: int
    d: float
    e_At: float
    paper_e_At: str
    e_g: float
    paper_e_g: str
    e_A_settled: float
    e_g_settled: float
    clear: float
    coll: int
    e_c_settled: float
    touch: int


def half_unit(printed: str) -> float:
    """Half a unit in the last printed place: how far a correctly rounded print may be off."""
    decimals = len(printed.partition(".")[2])
    return 0.5 * 10.0**-decimals


def readme_table(
    text: str, holding: str = "paper-test1"
) -> tuple[list[str], list[tuple[str, ...]]]:
    """The header and rows of the README's ``fleet eval`` block that has a row of scenario
    ``holding`` (the Table II block by default; ``...`` lines skipped)."""
    blocks = re.findall(r"^```[^\n]*\n(.*?)^```", text, flags=re.M | re.S)
    tables = [
        b for b in blocks if re.match(r"\s*scenario\s+method\s+filter", b) and f" {holding} " in b
    ]
    assert len(tables) == 1, f"README.md has one block of fleet eval output with {holding}"
    lines = tables[0].splitlines()
    header = re.split(r" {2,}", lines[0].strip())
    rows = [tuple(line.split()) for line in lines[1:] if line.strip() and line.strip() != "..."]
    return header, rows


def parse_row(cells: tuple[str, ...]) -> Row:
    assert len(cells) == len(HEADER), cells
    s, m, f, n_t, n_r, d, e_At, p1, e_g, p2, e_As, e_gs, clear, coll, e_cs, touch = cells
    return Row(
        s,
        m,
        f,
        int(n_t),
        int(n_r),
        float(d),
        float(e_At),
        p1,
        float(e_g),
        p2,
        float(e_As),
        float(e_gs),
        float(clear),
        int(coll),
        float(e_cs),
        int(touch),
    )


def check_row(cells: tuple[str, ...]) -> list[str]:
    """What in one README row disagrees with the pins, Table II, the scenario or a fresh run."""
    row = parse_row(cells)
    case = (row.scenario, row.method)
    if case not in PINNED:
        return [f"{case}: no pinned case"]
    if row.filter not in ("off", "on"):
        return [f"{case}: filter {row.filter!r}"]
    wrong: list[str] = []
    safety = row.filter == "on"
    report = paper_report(*case, safety=safety)
    # The filter-off rows are the paper's law as published: the pins. The filter-on rows are
    # compared with a fresh lockstep run (the pin's precision is the print's there).
    pins = (
        PINNED[case]
        if not safety
        else (
            report.e_At,
            report.e_g,
            report.e_A_settled,
            report.e_g_settled,
            report.collisions,
        )
    )
    pinned_columns = {"e_At": 6, "e_g": 8, "e_A_settled": 10, "e_g_settled": 11}
    for (name, column), pin in zip(pinned_columns.items(), pins[:4], strict=True):
        quoted = getattr(row, name)
        # the README rounds the true value to its last digit, the pin to five decimals
        if abs(quoted - pin) > half_unit(cells[column]) + 0.5e-5 + 1e-12:
            wrong.append(f"{case} {name}: README {quoted}, pinned {pin}")
    if row.coll != pins[4]:
        wrong.append(f"{case} collisions: README {row.coll}, pinned {pins[4]}")
    touch = (
        report.target_contacts
        + report.robot_contacts
        + report.arena_violations
        + report.obstacle_contacts
    )
    if row.touch != touch:
        wrong.append(f"{case} touch: README {row.touch}, lockstep {touch}")
    if abs(row.e_c_settled - report.e_c_settled) > half_unit(cells[14]) + 1e-12:
        wrong.append(f"{case} e_c set: README {row.e_c_settled}, lockstep {report.e_c_settled}")
    paper = TABLE_II.get(case)
    paper_cells = (f"{paper.e_At:.4f}", f"{paper.e_g:.4f}") if paper else ("-", "-")
    if (row.paper_e_At, row.paper_e_g) != paper_cells:
        wrong.append(f"{case} paper: README {row.paper_e_At}/{row.paper_e_g}, Table II {paper}")
    scenario = load_scenario(SCENARIOS / f"{row.scenario}.toml")
    shape = (len(scenario.targets), len(scenario.robots), scenario.control.d)
    if (row.n_t, row.n_r, row.d) != pytest.approx(shape):
        wrong.append(f"{case} n_t/n_r/d: README {(row.n_t, row.n_r, row.d)}, scenario {shape}")
    clear = report.min_clearance_settled  # not pinned: a fresh lockstep run
    if abs(row.clear - clear) > half_unit(cells[12]) + 1e-12:
        wrong.append(f"{case} clear: README {row.clear}, lockstep {clear:.4f}")
    return wrong


def test_readme_table_ii_block_has_fleet_evals_header_and_every_case() -> None:
    header, rows = readme_table(README.read_text())
    assert header == HEADER
    assert sorted((r[0], r[1], r[2]) for r in rows) == sorted(
        (*case, f) for case in CASES for f in ("off", "on")
    )


def test_readme_table_ii_block_agrees_with_the_pins() -> None:
    _, rows = readme_table(README.read_text())
    wrong = [w for cells in rows for w in check_row(cells)]
    assert wrong == []


def test_the_check_catches_a_drifted_readme_row() -> None:
    # the README's center row before this test existed: e_g set and collisions from older code
    old = (
        "paper-test5 center off 5 5 1.5 0.0069 0.0493 0.8165 0.8165 0.0013 0.9172 0.18 1592 "
        "0.9726 1574"
    )
    wrong = check_row(tuple(old.split()))
    assert any("e_g:" in w for w in wrong)  # 0.8165 printed where the code gives 0.8143
    assert any("e_g_settled" in w for w in wrong)
    assert any("collisions" in w for w in wrong)
    assert any("clear" in w for w in wrong)


def test_readme_safety_block_agrees_with_fresh_lockstep_runs() -> None:
    header, rows = readme_table(README.read_text(), holding="line-crowd")
    assert header == HEADER
    assert len(rows) >= 6
    wrong: list[str] = []
    for cells in rows:
        row = parse_row(cells)
        r = paper_report(row.scenario, row.method, safety=row.filter == "on")
        touch = r.target_contacts + r.robot_contacts + r.arena_violations + r.obstacle_contacts
        if (row.coll, row.touch) != (r.collisions, touch):
            wrong.append(
                f"{row[:3]} coll/touch: README {row.coll}/{row.touch}, {r.collisions}/{touch}"
            )
        for name, column, value in (
            ("e_A set", 10, r.e_A_settled),
            ("e_g set", 11, r.e_g_settled),
            ("clear", 12, r.min_clearance_settled),
            ("e_c set", 14, r.e_c_settled),
        ):
            if abs(float(cells[column]) - value) > half_unit(cells[column]) + 1e-12:
                wrong.append(f"{row[:3]} {name}: README {cells[column]}, lockstep {value:.5f}")
    assert wrong == []


# ---- docs/runtime.md ----------------------------------------------------------------------

LOCKSTEP_T5 = ("paper-test5", "hull")


def _flat(path: Path) -> str:
    return " ".join(path.read_text().split())


def test_runtime_md_quotes_the_pinned_lockstep_e_g_of_test5() -> None:
    text = _flat(DOCS / "runtime.md")
    pin = PINNED[LOCKSTEP_T5][3]
    quoted = re.findall(r"settled e_g [0-9.]+ m against ([0-9.]+) in lockstep", text)
    assert quoted, "runtime.md compares a live settled e_g with the lockstep one"
    row = re.search(r"\| paper-test5, settled e_g live / lockstep \| ([^|]*) \|", text)
    assert row is not None, "runtime.md's figures table has the paper-test5 row"
    pairs = re.findall(r"([0-9.]+) / ([0-9.]+) m at ([0-9.]+)×", row.group(1))
    assert [speed for _, _, speed in pairs] == ["1", "4"]
    for lockstep in [*quoted, *(ls for _, ls, _ in pairs)]:
        assert float(lockstep) == pytest.approx(pin, abs=half_unit(lockstep) + 1e-12)
    if "no collisions" in row.group(1):
        assert PINNED[LOCKSTEP_T5][4] == 0


# ---- docs/scenarios.md, docs/tuning.md, docs/control.md -----------------------------------


def test_scenarios_md_quotes_the_pinned_worst_settled_e_g() -> None:
    text = _flat(DOCS / "scenarios.md")
    m = re.search(r"worst case (paper-test\w+): ([0-9.]+) m against", text)
    assert m is not None
    name, quoted = m.group(1), m.group(2)
    worst_e_g, worst_name = max((PINNED[c][3], c[0]) for c in PINNED if c[1] == "hull")
    assert name == worst_name
    assert float(quoted) == pytest.approx(worst_e_g, abs=half_unit(quoted))


def test_tuning_md_quotes_the_pinned_worst_figures() -> None:
    text = _flat(DOCS / "tuning.md")
    m = re.search(
        r"settled e_g ([0-9.]+) m \(Test (\w+)\), settled e_A ([0-9.]+) rad \(Test (\w+)\), "
        r"e_At at most ([0-9.]+) of the paper's row",
        text,
    )
    assert m is not None
    e_g, t_g, e_A, t_A, ratio = m.groups()
    hull = [c for c in PINNED if c[1] == "hull"]
    worst_g = max(hull, key=lambda c: PINNED[c][3])
    worst_A = max(hull, key=lambda c: PINNED[c][2])
    worst_ratio = max(PINNED[c][0] / TABLE_II[c].e_At for c in hull)
    assert (f"paper-test{t_g}", f"paper-test{t_A}") == (worst_g[0], worst_A[0])
    assert float(e_g) == pytest.approx(PINNED[worst_g][3], abs=half_unit(e_g) + 0.5e-5)
    assert float(e_A) == pytest.approx(PINNED[worst_A][2], abs=half_unit(e_A) + 0.5e-5)
    assert float(ratio) == pytest.approx(worst_ratio, abs=half_unit(ratio))
    center = re.search(r"settled e_g ([0-9.]+) m and ([0-9.]+) m on Tests 4 and 5", text)
    assert center is not None
    for quoted, name in zip(center.groups(), ("paper-test4", "paper-test5"), strict=True):
        pin = PINNED[(name, "center")][3]
        assert float(quoted) == pytest.approx(pin, abs=half_unit(quoted) + 0.5e-5)


def test_control_md_quotes_test5s_clearance() -> None:
    text = _flat(DOCS / "control.md")
    m = re.search(r"\(paper-test5: ([0-9.]+) m with d = 1\.5 m\)", text)
    assert m is not None
    quoted = m.group(1)
    clear = paper_report("paper-test5", "hull").min_clearance_settled
    assert float(quoted) == pytest.approx(clear, abs=half_unit(quoted))

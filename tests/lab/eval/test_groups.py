"""``fleet scenarios random`` (lab.eval.groups): the same files for a seed, every file loads,
and the ranges of issue 23 hold on the loaded files (a property test over seeds) and are
reached (over 200 groups)."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fleet.config.loader import decode_scenario, load_scenario
from fleet.config.schema import Scenario
from lab.cli import cli
from lab.eval import groups
from lab.eval.groups import Group, random_group, random_groups, scenario_text


def _scenario(group: Group) -> Scenario:
    return decode_scenario(scenario_text(group), f"{group.name}.toml")


def _speeds(s: Scenario) -> list[float]:
    """Every target's speed on every segment of its path, m/s."""
    return [
        math.hypot(x1 - x0, y1 - y0) / (t1 - t0)
        for t in s.targets
        for (t0, x0, y0), (t1, x1, y1) in itertools.pairwise(t.path)
    ]


def _extent(points: list[tuple[float, float]], axis: float, radius: float) -> tuple[float, float]:
    c, s = math.cos(axis), math.sin(axis)
    along = [x * c + y * s for x, y in points]
    across = [-x * s + y * c for x, y in points]
    return (max(along) - min(along) + 2 * radius, max(across) - min(across) + 2 * radius)


def test_a_group_is_the_same_text_on_every_call_and_whatever_the_count() -> None:
    a = [scenario_text(g) for g in random_groups(7, 5)]
    b = [scenario_text(g) for g in random_groups(7, 3)]
    assert a[:3] == b
    assert scenario_text(random_group(7, 4)) == a[4]
    assert len(set(a)) == 5  # five different groups
    assert scenario_text(random_group(8, 0)) != a[0]  # another seed, another group


def test_the_command_writes_the_same_files_byte_for_byte(tmp_path: Path) -> None:
    for out in ("a", "b"):
        assert (
            cli(
                ["scenarios", "random", "--seed", "3", "--count", "6", "--out", str(tmp_path / out)]
            )
            == 0
        )
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == [f"random-3-{k:03d}.toml" for k in range(6)]
    for name in names:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    assert (tmp_path / "a" / names[2]).read_text() == scenario_text(random_group(3, 2))


def test_every_written_file_loads_and_fleet_eval_runs_them(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert (
        cli(["scenarios", "random", "--seed", "11", "--count", "40", "--out", str(tmp_path)]) == 0
    )
    printed = capsys.readouterr().out.split()
    files = sorted(tmp_path.glob("*.toml"))
    assert sorted(printed) == [str(p) for p in files]
    assert len(files) == 40
    loaded = [load_scenario(p) for p in files]
    assert len({s.name for s in loaded}) == 40
    assert {s.control.method for s in loaded} == {"clearance"}  # the default: named by no file
    # fleet eval DIR/*.toml, shortened: every file runs, one row each
    assert cli(["eval", *map(str, files[:3]), "--filter", "on", "--set", "duration=0.5"]) == 0
    rows = capsys.readouterr().out.splitlines()
    assert [r.split()[0] for r in rows[1:]] == [s.name for s in loaded[:3]]


def test_a_bad_out_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    file = tmp_path / "f"
    file.write_text("")
    assert cli(["scenarios", "random", "--seed", "1", "--out", str(file)]) == 2
    err = capsys.readouterr().err
    assert err == f"fleet scenarios random: --out {file}: not a directory\n"


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(-(2**40), 2**40), number=st.integers(0, 10_000))
def test_the_ranges_hold_on_the_loaded_file(seed: int, number: int) -> None:
    g = random_group(seed, number)
    s = _scenario(g)  # loads: the schema's start checks (no body overlaps at t = 0) pass
    assert 1 <= len(s.targets) <= 8
    assert 3 <= len(s.robots) <= 10
    assert 0.7 <= s.control.d <= 1.5
    assert (s.duration, s.rate) == (60.0, 50.0)
    assert max(_speeds(s)) <= groups.SPEED_MAX
    radius = s.safety.target_radius
    starts = [(t.path[0][1], t.path[0][2]) for t in s.targets]
    # compact to 6:1: the rectangle's sides, and the bodies inside it and no more elongated
    assert 1.0 <= g.aspect <= groups.ASPECT_MAX
    assert g.length == pytest.approx(g.aspect * g.width)
    along, across = _extent(starts, g.axis, radius)
    assert along <= g.length + 0.002
    assert across <= g.width + 0.002
    assert max(along, across) <= groups.ASPECT_MAX * min(along, across) + 0.01
    for a, b in itertools.combinations(starts, 2):
        assert math.dist(a, b) >= groups.TARGET_SPACING
    # the robots: on one ring around the group, anywhere on it, >= 0.6 m apart, clear of it
    for r in s.robots:
        assert math.dist(r.pose[:2], g.center) == pytest.approx(g.ring, abs=0.002)
        for p in starts:
            gap = math.dist(r.pose[:2], p) - r.spec.body_radius - radius
            assert gap >= groups.RING_CLEAR - 0.002
    for r1, r2 in itertools.combinations(s.robots, 2):
        assert math.dist(r1.pose[:2], r2.pose[:2]) >= groups.ROBOT_SPACING
    # splitting: the two halves never close in on each other
    knots = sorted({k[0] for t in s.targets for k in t.path})
    spacing = [
        min(
            (math.dist(a, b) for a, b in itertools.combinations(_at(s, t), 2)),
            default=math.inf,
        )
        for t in knots
    ]
    assert all(later >= spacing[0] - 0.003 for later in spacing)


def _at(s: Scenario, t: float) -> list[tuple[float, float]]:
    """The targets' knots at time ``t`` (every target has a knot at every knot time)."""
    out = []
    for target in s.targets:
        x, y = next((k[1], k[2]) for k in target.path if k[0] == t)
        out.append((x, y))
    return out


def test_200_groups_reach_every_range() -> None:
    gs = random_groups(0, 200)
    assert {len(g.targets) for g in gs} == set(range(1, 9))
    assert {len(g.robots) for g in gs} == set(range(3, 11))
    aspects = [g.aspect for g in gs if len(g.targets) > 1]
    assert min(aspects) < 1.2
    assert max(aspects) > 5.5
    speeds = [s for g in gs for s in _speeds(_scenario(g))]
    assert max(speeds) > 0.14
    split = [g for g in gs if g.split_s is not None]
    assert 40 < len(split) < 160
    assert all(len(g.targets) >= 2 for g in split)
    assert any(math.hypot(*g.drift) == 0.0 for g in gs)  # some stand still
    # "anywhere on the ring": robots' angles around the centre are not evenly spaced
    gaps = []
    for g in gs:
        angles = sorted(math.atan2(y - g.center[1], x - g.center[0]) for x, y, _ in g.robots)
        steps = [b - a for a, b in itertools.pairwise([*angles, angles[0] + 2 * math.pi])]
        gaps.append(max(steps) / min(steps))
    assert max(gaps) > 3.0


def test_a_negative_number_or_count_is_refused() -> None:
    with pytest.raises(ValueError, match="index must be >= 0"):
        random_group(1, -1)
    with pytest.raises(ValueError, match="count must be >= 1"):
        random_groups(1, 0)

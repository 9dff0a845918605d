"""``fleet up --agents-per-process K``: which process each robot's agent and guard run in.
Nothing here starts a process."""

from __future__ import annotations

import pytest

from lab.live.up import _hosts, _unique

IDS = ["r1", "r2", "r3", "r4", "r5"]


def _robots(argv: list[str]) -> list[str]:
    return [argv[k + 1] for k, a in enumerate(argv) if a == "--robot"]


@pytest.mark.parametrize(
    ("k", "groups"),
    [
        (1, [["r1"], ["r2"], ["r3"], ["r4"], ["r5"]]),
        (3, [["r1", "r2", "r3"], ["r4", "r5"]]),
        (5, [IDS]),
        (9, [IDS]),
    ],
)
def test_robots_go_k_to_a_process_in_team_order(k: int, groups: list[list[str]]) -> None:
    children = _hosts("agent", "robot_agent", IDS, k, "s.toml", speed=2.0, common=["--fleet", "f"])
    procs = _unique(children)
    assert [_robots(p.argv) for p in procs] == groups
    assert [p.name for p in procs] == [f"agent {','.join(g)}" for g in groups]
    for p in procs:
        assert p.argv[1:4] == ["-m", "robot_agent", "s.toml"]
        assert p.argv[-4:] == ["--speed", "2.0", "--fleet", "f"]
        assert not p.essential
    for rid, child in children.items():  # each robot's entry is the process that hosts it
        assert rid in _robots(child.argv)


def test_a_guard_host_is_named_so_that_its_restart_says_it_is_disarmed() -> None:
    (child,) = _unique(_hosts("guard", "robot_guard", IDS[:2], 2, "s.toml", speed=1.0, common=[]))
    assert child.name.startswith("guard ")
    assert child.argv[1:3] == ["-m", "robot_guard"]

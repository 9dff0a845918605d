"""The fleet-file hash: the same settings give the same hash, whatever the text; any setting
changes it; where a process connects and finds its keys does not."""

from __future__ import annotations

import re

import pytest

from fleet.config.digest import HASH_CHARS, canonical, team_hash
from fleet.config.loader import decode_team
from tests.conftest import ROOT

TEAM = """
name = "t"
rate = 50.0
[control]
d = 0.9
d0 = 1.0
[[robots]]
id = "r1"
pose = [1.0, 0.0, 0.0]
[[robots]]
id = "r2"
pose = [0.0, 1.0, 1.5]
[[robots]]
id = "r3"
pose = [-1.0, 0.0, 3.0]
"""

# The same settings: comments, spacing, tables in another order, ints for floats, defaults spelt.
SAME = """
# a comment
rate = 50      # an int
name   = "t"

[[robots]]
id = "r1"
pose = [1, 0, 0]     # ints
model = "waffle_pi"  # the default model, spelt out

[[robots]]
id    = "r2"
pose  = [0.0, 1.0, 1.5]
[[robots]]
id = "r3"
pose = [-1.0, 0.0, 3.0]

[control]
method = "clearance"  # the default
d0 = 1
d = 0.9

[safety]
enabled = true
"""


def _hash(text: str, *overrides: str) -> str:
    return team_hash(decode_team(text, "<test>", overrides))


def test_a_hash_is_twelve_hex_digits() -> None:
    assert re.fullmatch(f"[0-9a-f]{{{HASH_CHARS}}}", _hash(TEAM))
    assert HASH_CHARS == 12


def test_formatting_comments_order_and_spelt_defaults_do_not_change_it() -> None:
    assert _hash(SAME) == _hash(TEAM)


@pytest.mark.parametrize(
    "override",
    [
        "control.kp=2.0",
        "control.d=1.0",
        "control.v_max=0.2",
        "control.order=listed",
        "rate=40.0",
        "name=u",
        "safety.margin=0.1",
        "safety.enabled=false",
        "ros2.stamped=true",
        "arena.x=[-3.0, 3.0]",
    ],
)
def test_any_setting_changes_it(override: str) -> None:
    extra = ["arena.y=[-3.0, 3.0]"] if override.startswith("arena") else []  # a whole arena
    assert _hash(TEAM, override, *extra) != _hash(TEAM)


def test_a_robot_s_pose_or_model_or_the_order_of_robots_changes_it() -> None:
    moved = TEAM.replace("pose = [1.0, 0.0, 0.0]", "pose = [1.0, 0.0, 0.1]")
    assert _hash(moved) != _hash(TEAM)
    burger = TEAM.replace('id = "r1"\n', 'id = "r1"\nmodel = "burger"\n')
    assert _hash(burger) != _hash(TEAM)
    swapped = TEAM.replace('"r1"', '"rX"').replace('"r2"', '"r1"').replace('"rX"', '"r2"')
    assert _hash(swapped) != _hash(TEAM)


def test_the_router_and_the_key_directory_do_not_count() -> None:
    here = 'router = "tcp/192.168.1.10:7447"\n' + TEAM + '[security]\ndir = "keys/lab"\n'
    there = 'router = "tcp/10.0.0.1:7447"\n' + TEAM + '[security]\ndir = "/etc/fleet/keys"\n'
    assert _hash(here) == _hash(there) == _hash(TEAM)


def test_the_canonical_form_is_json_of_the_settings_by_name() -> None:
    text = canonical(decode_team(TEAM, "<test>")).decode()
    assert text.startswith('{"name":"t","rate":50.0,"control":{"method":"clearance","d":0.9,')
    assert "router" not in text
    assert "security_dir" not in text


def test_the_shipped_lab_file_and_its_copy_with_a_changed_gain() -> None:
    lab = (ROOT / "deploy" / "fleets" / "lab.toml").read_text()
    assert _hash(lab) == _hash(lab + "\n# a robot's copy, with a comment added\n")
    assert _hash(lab, "control.kp=1.5") != _hash(lab)

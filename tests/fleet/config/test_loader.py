"""The translation of msgspec's errors into one-line messages, pinned to msgspec's wording.

:mod:`fleet.config.loader` reads msgspec's error text with a few patterns. Each case gives the
text msgspec raises today and the line a user sees; if a msgspec upgrade rewords an error, the
first assertion fails here instead of a user getting a garbled message.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import msgspec
import pytest

from fleet.config.loader import ConfigError, _explain, decode_scenario, decode_team
from fleet.config.rig import load_rig
from fleet.config.schema import Scenario
from tests.fleet.config.test_schema import BASE

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10: the same parser, as a package
    import tomli as tomllib


def _raw(edit: tuple[str, str] | None) -> dict[str, Any]:
    text = BASE if edit is None else BASE.replace(*edit)
    return tomllib.loads(text)


CASES = [
    pytest.param(
        ("d = 1.5", "d = 1.5\nkq = 1"),
        "Object contains unknown field `kq` - at `$.control`",
        "control.kq: unknown field (known: method, d, d0, center_radius, kp, ki, kd, kv, kw, "
        "i_max, d_tau, v_max, w_max, order)",
        id="unknown",
    ),
    pytest.param(
        ("d = 1.5", "d0 = 1.0"),
        "Object missing required field `d` - at `$.control`",
        "control.d: missing required field",
        id="missing",
    ),
    pytest.param(
        ("d = 1.5", 'd = 1.5\nmethod = "ring"'),
        "Invalid enum value 'ring' - at `$.control.method`",
        "control.method: expected one of 'hull', 'center', 'clearance', got 'ring'",
        id="enum",
    ),
    pytest.param(
        ("pose = [3.0, 0.0, 0.0]", "pose = [3.0, 0.0]"),
        "Expected `array` of length 3, got 2 - at `$.robots[0].pose`",
        "robots[0].pose: expected an array of 3 numbers, got 2 items",
        id="length",
    ),
    pytest.param(
        ("d = 1.5", 'd = "far"'),
        "Expected `float`, got `str` - at `$.control.d`",
        "control.d: expected a number, got a string 'far'",
        id="type",
    ),
    pytest.param(
        ("d = 1.5", "d = -1.0"),
        "Expected `float` > 0.0 - at `$.control.d`",
        "control.d: must be > 0, got -1.0",
        id="bound",
    ),
    pytest.param(
        ("d = 1.5", "d = 1.5\nkp = -2"),
        "Expected `float` >= 0.0 - at `$.control.kp`",
        "control.kp: must be >= 0, got -2.0",
        id="bound-optional",
    ),
    pytest.param(
        ("d = 1.5", "d = nan"),
        "Expected `float` > 0.0 - at `$.control.d`",
        "control.d: must be finite, got nan",
        id="bound-nan",
    ),
]


@pytest.mark.parametrize(("edit", "msgspec_says", "user_sees"), CASES)
def test_msgspec_wording_and_our_line(
    edit: tuple[str, str], msgspec_says: str, user_sees: str
) -> None:
    raw = _raw(edit)
    with pytest.raises(msgspec.ValidationError) as info:
        msgspec.convert(raw, Scenario)
    assert str(info.value) == msgspec_says
    field, problem = _explain(info.value, raw)
    assert f"{field}: {problem}" == user_sees
    with pytest.raises(ConfigError) as err:
        decode_scenario(BASE.replace(*edit), "x.toml")
    assert str(err.value) == f"x.toml: {user_sees}"


def test_a_bound_with_both_ends_names_the_interval() -> None:
    fleet_file = BASE.replace("duration = 10.0\n", "").split("[[targets]]")[0]
    with pytest.raises(ConfigError) as err:
        decode_team(fleet_file + "[ros2]\ndomain = 300\n", "f.toml")
    assert str(err.value) == "f.toml: ros2.domain: must be in [0, 232], got 300"


def test_inf_passes_the_bound_and_is_caught_as_not_finite() -> None:
    with pytest.raises(ConfigError) as err:
        decode_scenario(BASE.replace("d = 1.5", "d = inf"), "x.toml")
    assert str(err.value) == "x.toml: control.d: must be finite, got inf"


# -- errors that name the right thing (issue 14) ----------------------------------------------

LAB = Path(__file__).resolve().parents[3] / "deploy" / "fleets" / "lab.toml"


def test_a_stray_duration_in_a_fleet_file_is_named_not_the_router() -> None:
    text = LAB.read_text().replace("rate = 50.0", "rate = 50.0\nduration = 10.0", 1)
    with pytest.raises(ConfigError) as info:
        decode_team(text, "lab.toml")
    assert str(info.value).startswith("lab.toml: duration: a fleet file has no duration")
    assert "router" in str(info.value)  # why it then refused: a scenario has no router


@pytest.mark.parametrize("ident", ["r 1", "r/1", "r*", "r1\t"])
def test_a_robot_id_that_cannot_name_a_key_is_refused(ident: str) -> None:
    text = LAB.read_text().replace('id = "r1"', f"id = {ident!r}".replace("'", '"'), 1)
    with pytest.raises(ConfigError, match=r"robots\[0\]\.id: .* must be letters, digits"):
        decode_team(text, "lab.toml")


def test_an_enum_in_a_list_of_tables_lists_its_values(tmp_path: Path) -> None:
    rig = (LAB.parents[1] / "rigs" / "qualisys-lab.toml").read_text()
    path = tmp_path / "rig.toml"
    path.write_text(rig.replace('kind = "robot"', 'kind = "robots"', 1))
    with pytest.raises(ConfigError) as info:
        load_rig(path)
    assert str(info.value) == (
        f"{path}: bodies[0].kind: expected one of 'robot', 'target', got 'robots'"
    )

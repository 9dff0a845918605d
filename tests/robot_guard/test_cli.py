"""robot-guard's bad inputs: one line naming what is wrong, exit status 2, before any Zenoh."""

from __future__ import annotations

from pathlib import Path

import pytest

from robot_guard.process import cli
from tests.conftest import ROOT

PAIR = str(ROOT / "deploy" / "scenarios" / "pair.toml")


def test_an_unknown_robot_is_one_line_and_exit_2(caplog: pytest.LogCaptureFixture) -> None:
    assert cli([PAIR, "--robot", "r9"]) == 2
    assert [r.getMessage() for r in caplog.records] == [
        f"{PAIR}: no robot 'r9' (robots: r1, r2, r3, r4)"
    ]


def test_a_missing_file_is_one_line_and_exit_2(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    missing = tmp_path / "nope.toml"
    assert cli([str(missing), "--robot", "r1"]) == 2
    (record,) = caplog.records
    assert str(missing) in record.getMessage()
    assert "\n" not in record.getMessage()


@pytest.mark.parametrize(
    "flags", [["--timeout", "0"], ["--rate", "-5"], ["--speed", "nan"], ["--ros2-keys", "dds"]]
)
def test_bad_flags_exit_2(flags: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        cli([PAIR, "--robot", "r1", *flags])
    assert exit_.value.code == 2
    assert flags[0] in capsys.readouterr().err

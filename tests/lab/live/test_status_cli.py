"""``fleet status``'s arguments: checked before any session opens, each problem one line and
exit 2 (no router needed)."""

from __future__ import annotations

from pathlib import Path

import pytest

from lab.cli import cli


def test_a_missing_team_file_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli(["status", "--team", str(tmp_path / "nope.toml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith("fleet status: ")
    assert "nope.toml" in err[0]
    assert "cannot read file" in err[0]


def test_a_key_directory_that_is_not_there_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli(["status", "--tls", str(tmp_path / "keys")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"fleet status: {tmp_path / 'keys'}: no such key directory (make one with fleet keys init)"
    ]


@pytest.mark.parametrize("flag", ["--wait", "--interval"])
def test_a_wait_or_interval_must_be_positive(flag: str) -> None:
    with pytest.raises(SystemExit) as exit_:
        cli(["status", flag, "0"])
    assert exit_.value.code == 2

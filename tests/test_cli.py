"""The ``fleet`` command as a user runs it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from lab.cli import cli

SCENARIOS = Path(__file__).resolve().parents[1] / "deploy" / "scenarios"
REQUIRED = {
    "scenario",
    "method",
    "n_r",
    "n_t",
    "d",
    "duration",
    "steps",
    "e_At",
    "e_Amax",
    "e_g",
    "e_A_settled",
    "e_g_settled",
    "min_clearance",
    "min_clearance_settled",
    "min_robot_distance",
    "min_target_distance",
    "collisions",
    "mean_V",
    "per_robot",
    "e_c",
    "e_c_settled",
    "min_robot_target_distance",
    "target_contacts",
    "robot_contacts",
    "arena_violations",
    "obstacle_contacts",
    "filter_active",
    "filter_infeasible",
    "order",
    "safety",
}


def test_eval_writes_report_json_with_the_required_fields(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = cli(
        [
            "eval",
            str(SCENARIOS / "paper-test6a.toml"),
            "--set",
            "duration=6",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    report = json.loads((tmp_path / "report.json").read_text())
    assert set(report) >= REQUIRED
    assert report["steps"] == 300
    assert set(report["per_robot"]["r1"]) >= {"e_g", "mean_V", "min_clearance"}
    out = capsys.readouterr().out.splitlines()
    assert out[1].split()[:2] == ["paper-test6a", "hull"]
    assert "0.0487" in out[1]  # the paper's e_At for Test 6A stands beside ours


def test_eval_runs_each_scenario_without_and_with_the_filter_by_default(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pillar = str(SCENARIOS / "pillar.toml")
    base = ["eval", pillar, "--method", "hull", "--set", "duration=20"]
    assert cli([*base, "--out", str(tmp_path / "p")]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines()[1:]]
    assert [r[:3] for r in rows] == [["pillar", "hull", "off"], ["pillar", "hull", "on"]]
    on = json.loads((tmp_path / "p" / "report.json").read_text())
    off = json.loads((tmp_path / "p-nofilter" / "report.json").read_text())
    assert (off["safety"], on["safety"]) == (False, True)
    assert off["obstacle_contacts"] > 0  # the paper's law runs into the pillar
    assert on["obstacle_contacts"] == 0
    assert rows[0][-1] == str(off["obstacle_contacts"])  # the touch column
    # --set safety.enabled chooses one run; --filter too.
    assert cli([*base, "--set", "safety.enabled=false"]) == 0
    assert [r[2] for r in (x.split() for x in capsys.readouterr().out.splitlines()[1:])] == ["off"]
    assert cli([*base, "--filter", "on"]) == 0
    assert [r[2] for r in (x.split() for x in capsys.readouterr().out.splitlines()[1:])] == ["on"]


def test_eval_of_several_scenarios_writes_one_directory_each(tmp_path: Path) -> None:
    files = [str(SCENARIOS / f"paper-test{k}.toml") for k in ("4", "5")]
    assert (
        cli(["eval", *files, "--method", "center", "--set", "duration=2", "--out", str(tmp_path)])
        == 0
    )
    for name in ("paper-test4", "paper-test5"):
        assert json.loads((tmp_path / name / "report.json").read_text())["method"] == "center"


def test_bad_scenario_exits_2_with_one_line_naming_file_and_field(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    text = (SCENARIOS / "paper-test1.toml").read_text().replace("d = 1.5", "d = -1.0")
    bad.write_text(text)
    proc = subprocess.run(
        [sys.executable, "-m", "fleet", "eval", str(bad)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "bad.toml" in lines[0]
    assert "control.d" in lines[0]
    assert "Traceback" not in proc.stderr
    assert proc.stdout == ""


def test_bad_override_is_reported_before_anything_runs(
    capsys: pytest.CaptureFixture[str],
) -> None:
    code = cli(["eval", str(SCENARIOS / "paper-test1.toml"), "--set", "control.kpp=1"])
    assert code == 2
    captured = capsys.readouterr()
    assert "control.kpp" in captured.err
    assert captured.out == ""


def test_missing_file_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli(["eval", "no/such/file.toml"]) == 2
    assert "no/such/file.toml" in capsys.readouterr().err


def test_two_scenarios_with_one_name_are_refused(capsys: pytest.CaptureFixture[str]) -> None:
    path = str(SCENARIOS / "pair.toml")
    assert cli(["eval", path, path]) == 2
    assert "name" in capsys.readouterr().err


def test_bench_control_prints_the_documented_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli(["bench", "control", "--iterations", "20"]) == 0
    cases = json.loads(capsys.readouterr().out)["cases"]
    assert {(c["n_r"], c["n_t"]) for c in cases} >= {(7, 5), (100, 100)}
    assert all(0 < c["p50_us"] <= c["p99_us"] for c in cases)


def _png_size(path: Path) -> tuple[int, int]:
    """(width, height) from a PNG's IHDR chunk."""
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    assert head[12:16] == b"IHDR"
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def test_view_of_a_missing_file_exits_2_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "nothing-here.rrd"
    assert cli(["view", str(missing)]) == 2
    assert str(missing) in _one_line(capsys.readouterr().err)


def test_view_without_a_display_says_how_to_view_and_opens_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    recording = tmp_path / "run.rrd"
    recording.write_bytes(b"RRF2")  # only its existence matters here
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    opened: list[object] = []

    def viewer(*args: object, **kwargs: object) -> int:
        opened.append(args)
        return 0

    monkeypatch.setattr(subprocess, "call", viewer)  # a viewer would start through these
    monkeypatch.setattr(subprocess, "Popen", viewer)
    assert cli(["view", str(recording)]) == 1
    assert opened == []
    err = _one_line(capsys.readouterr().err)
    assert "no display" in err
    assert f"rerun {recording.name}" in err  # where there is a display
    assert "--web-viewer" in err  # or in a browser, from here


def test_record_with_nowhere_to_record_exits_2_with_one_line(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert cli(["record", "--fleet", "nowhere"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("fleet record: ")
    assert all(flag in line for flag in ("--out", "--spawn", "--connect"))


def test_compare_of_two_eval_runs_writes_an_1800x1200_png(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pair = str(SCENARIOS / "pair.toml")
    assert cli(["eval", pair, "--set", "duration=2", "--out", str(tmp_path / "hull")]) == 0
    assert (
        cli(
            [
                "eval",
                pair,
                "--set",
                "duration=2",
                "--method",
                "center",
                "--out",
                str(tmp_path / "center"),
            ]
        )
        == 0
    )
    capsys.readouterr()
    png = tmp_path / "cmp" / "hull-vs-center.png"
    png.parent.mkdir()
    code = cli(
        [
            "compare",
            str(tmp_path / "hull"),
            str(tmp_path / "center"),
            "--out",
            str(png),
            "--label-a",
            "hull",
            "--label-b",
            "center",
        ]
    )
    assert code == 0
    assert _png_size(png) == (1800, 1200)
    assert str(png) in capsys.readouterr().err


def test_compare_of_a_directory_without_series_exits_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    run = tmp_path / "run"
    assert (
        cli(["eval", str(SCENARIOS / "pair.toml"), "--set", "duration=1", "--out", str(run)]) == 0
    )
    empty = tmp_path / "empty"
    empty.mkdir()
    capsys.readouterr()
    png = tmp_path / "cmp.png"
    assert cli(["compare", str(run), str(empty), "--out", str(png)]) == 2
    line = _one_line(capsys.readouterr().err)
    assert str(empty / "series.npz") in line
    assert not png.exists()


def test_fleet_router_help_tells_the_truth_about_its_mode() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "fleet", "router", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout
    assert "--mode" not in out  # always a router: no mode to choose, no "default: peer"
    assert "default: peer" not in out
    assert "--tls" in out

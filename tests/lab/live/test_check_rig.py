"""``fleet check-rig`` against the QTM emulator (loopback, a free port per test): a scripted body
is pushed along the lab's +x, then +y, then turned counter-clockwise, streamed Z-up, Y-up or
left-handed, and read through correct, mirrored and Y-up rigs."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from fleet.config.rig import load_rig
from fleet.node import exits
from lab.bench.qtm_emulator import (
    MIRROR_Y,
    Y_UP,
    Z_UP,
    GuidedMotion,
    Matrix,
    Pose,
    QtmEmulator,
)
from lab.cli import cli
from lab.live.check_rig import CheckError, pick_body

FAST = ["--no-prompt", "--timeout", "10", "--settle", "0.3"]
TIMEOUT = 60.0  # s a check subprocess may take at most (it takes about 4 s)


def _rig_file(tmp_path: Path, port: int, transform: str) -> Path:
    path = tmp_path / "rig.toml"
    path.write_text(
        f'name = "check"\nrate = 100.0\n[source]\nkind = "qualisys"\n'
        f'address = "127.0.0.1:{port}"\n[transform]\nunits = "mm"\n{transform}\n'
        '[[bodies]]\nname = "tb3_1"\nid = "r1"\n'
        '[[bodies]]\nname = "helmet_a"\nid = "t1"\nkind = "target"\n'
    )
    return path


def _check(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    transform: str,
    axes: Matrix = Z_UP,
    extra: tuple[str, ...] = (),
) -> tuple[int, list[str]]:
    """Run ``fleet check-rig`` in this process against an emulator streaming in ``axes``."""
    motion = GuidedMotion(move=0.5, rest=0.8, others=[Pose(0.0, 0.0)])
    with QtmEmulator(["tb3_1", "helmet_a"], motion, axes=axes) as emu:
        path = _rig_file(tmp_path, emu.port, transform)
        code = cli(["check-rig", str(path), *FAST, *extra])
    return code, capsys.readouterr().out.splitlines()


def test_a_correct_z_up_rig_passes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out = _check(tmp_path, capsys, 'x_axis = "x"\ny_axis = "y"')
    assert code == exits.OK, out
    assert "axes: x +, y +, right-handed, heading +" in out
    assert out[-1] == "ok: the rig agrees with the lab"
    assert any(
        line.startswith("start: the body stands at world (+0.500, -0.300) m") for line in out
    )


def test_a_mirrored_rig_is_reported_mirrored_and_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out = _check(tmp_path, capsys, 'y_axis = "-y"\nallow_mirror = true')
    assert code == exits.FAILURE
    assert "axes: x +, y -, left-handed (a mirror), heading -" in out
    assert any(line.startswith("refused: the rig maps the lab left-handed") for line in out)
    assert out[-1] == (
        "fix: y_axis looks mirrored: the body moved along world -y when pushed along +y; "
        "set x_axis = 'x', y_axis = 'y', up_axis = 'z' in [transform] and remove allow_mirror"
    )


def test_a_left_handed_mocap_under_a_plain_rig_gets_the_proper_map(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out = _check(tmp_path, capsys, "", axes=MIRROR_Y)
    assert code == exits.FAILURE
    assert "axes: x +, y -, left-handed (a mirror), heading -" in out
    assert out[-1].endswith("set x_axis = 'x', y_axis = '-y', up_axis = '-z' in [transform]")


def test_a_y_up_rig_reads_a_y_up_mocap_right(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out = _check(tmp_path, capsys, 'x_axis = "x"\ny_axis = "-z"\nup_axis = "y"', axes=Y_UP)
    assert code == exits.OK, out
    assert "axes: x +, y +, right-handed, heading +" in out
    assert "step 3 turn ccw: the heading changed by +60 deg: ok" in out


def test_a_z_up_rig_on_a_y_up_mocap_is_told_its_up_axis(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out = _check(tmp_path, capsys, "", axes=Y_UP)
    assert code == exits.FAILURE
    assert "up_axis 'z' looks wrong" in out[-1]
    assert out[-1].endswith("set x_axis = 'x', y_axis = '-z', up_axis = 'y' in [transform]")


def test_a_body_that_does_not_move_times_out_the_step(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out = _check(tmp_path, capsys, "", extra=("--body", "t1", "--timeout", "1.5"))
    assert code == exits.FAILURE
    assert out[-1].startswith("fix: step +x saw no motion of body 'helmet_a': no complete motion")


def test_a_mirror_without_allow_mirror_is_a_usage_error_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _rig_file(tmp_path, 1, 'y_axis = "-y"')
    assert cli(["check-rig", str(path), "--no-prompt"]) == exits.USAGE
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "left-handed" in err[0]
    assert err[0].startswith("fleet check-rig: ")


def test_the_body_is_picked_by_mocap_name_or_fleet_id(tmp_path: Path) -> None:
    rig = load_rig(_rig_file(tmp_path, 1, ""))
    assert (pick_body(rig, None), pick_body(rig, "helmet_a"), pick_body(rig, "t1")) == (0, 1, 1)
    with pytest.raises(CheckError, match=r"no body 'r9'; it has tb3_1 \(r1\), helmet_a \(t1\)"):
        pick_body(rig, "r9")


@pytest.mark.live
def test_the_interactive_command_waits_for_enter_at_each_step(tmp_path: Path) -> None:
    motion = GuidedMotion(move=0.5, rest=0.8)
    with QtmEmulator(["tb3_1"], motion) as emu:
        path = _rig_file(tmp_path, emu.port, "")
        run = subprocess.run(
            [sys.executable, "-m", "fleet", "check-rig", str(path), "--settle", "0.3"],
            input="\n\n\n",
            capture_output=True,
            text=True,
            timeout=TIMEOUT,
        )
    assert run.returncode == exits.OK, run.stdout + run.stderr
    assert run.stdout.count("press Enter to start") == 3
    assert run.stdout.splitlines()[-1] == "ok: the rig agrees with the lab"


def test_after_enter_only_the_last_settle_seconds_count() -> None:
    from lab.live.check_rig import _Feed
    from mocap_bridge.source import RawPose

    feed = _Feed(0)
    for k in range(20):
        feed(0.1 * k, [RawPose((float(k), 0.0, 0.0), (1.0, 0.0, 0.0))])
    feed(2.0, [None])  # not tracked: no sample
    kept = feed.drain(keep=0.5)
    assert [round(s.t, 1) for s in kept] == [1.4, 1.5, 1.6, 1.7, 1.8, 1.9]
    assert feed.drain(keep=0.5) == []
    assert feed.frames == 21

"""``fleet bench faults``: the e_A of an active set, the JSON it prints, and one short live run.

The figures themselves are the benchmark's business (docs/runtime.md, Benchmarks); the live
test only checks that a one-trial run on a 3-robot team prints every figure as a number.
"""

from __future__ import annotations

import json
import math
import subprocess

import numpy as np
import pytest

from fleet.config.loader import decode_scenario
from fleet.control.formation import active_reference, reference_positions
from fleet.control.geometry import convex_hull, hull_center
from fleet.wire.messages import Body, Frame
from lab.bench.faults import TeamAngle, Track, figures, frames_lost, summary
from lab.bench.transport import team_scenario
from lab.cli import cli
from tests.live.procs import Process

KEYS = ["trials", "kill_to_zero_ms", "freeze_to_zero_ms", "kill_to_still_ms", "reform_s"]
TARGETS = [(-0.7, -0.3), (0.2, -0.8), (0.9, -0.1), (0.5, 0.8), (-0.5, 0.6)]  # team_scenario's


def _frame(xy: np.ndarray, active: list[str] | None) -> Frame:
    robots = [
        Body(id=f"r{k + 1}", kind="robot", x=float(x), y=float(y), yaw=0.0)
        for k, (x, y) in enumerate(xy.tolist())
    ]
    targets = [Body(id=f"t{k}", kind="target", x=x, y=y) for k, (x, y) in enumerate(TARGETS)]
    return Frame(seq=1, stamp=0.0, bodies=robots + targets, active=active)


def _center() -> np.ndarray:
    return np.asarray(hull_center(convex_hull([list(t) for t in TARGETS])))


def test_e_a_is_taken_against_the_reference_of_the_robots_left() -> None:
    angle = TeamAngle(decode_scenario(team_scenario(5, 10.0)))
    ids = [f"r{k}" for k in range(1, 6)]
    five = _center() + 2.0 * reference_positions(5, 1.0)
    everyone, formed = angle(_frame(five, ids)) or ((), math.nan)
    assert everyone == tuple(ids)
    assert formed == pytest.approx(0.0, abs=1e-9)
    # r3 dropped out: the other four on the 4-robot circle (in their slot order) are formed,
    # wherever r3 stands; on the 5-robot circle they are not.
    mask = [r != "r3" for r in ids]
    four = _center() + 2.0 * active_reference(mask, 1.0)
    xy = five.copy()
    xy[mask] = four
    xy[2] = (9.0, -4.0)
    left = [r for r in ids if r != "r3"]
    active, e_A = angle(_frame(xy, left)) or ((), math.nan)
    assert active == tuple(left)
    assert e_A == pytest.approx(0.0, abs=1e-9)
    _, still_five = angle(_frame(five, left)) or ((), math.nan)
    assert still_five > 0.02


def test_a_frame_without_an_active_list_or_a_robot_gives_no_e_a() -> None:
    angle = TeamAngle(decode_scenario(team_scenario(4, 10.0)))
    xy = _center() + 2.0 * reference_positions(4, 1.0)
    assert angle(_frame(xy, None)) is None
    assert angle(_frame(xy[:3], ["r1", "r2", "r3"])) is None


def test_the_json_has_the_issue_keys_in_order_then_the_extras() -> None:
    result = summary(3, [4.0, 9.0, 5.0], [240.0, 251.0, 238.0], [30.0, 41.0, 29.5], [], extra=1)
    assert list(result) == [*KEYS, "extra"]
    assert result["trials"] == 3
    assert result["kill_to_zero_ms"] == {"p50": 5.0, "max": 9.0}
    assert result["freeze_to_zero_ms"] == {"p50": 240.0, "max": 251.0}
    assert result["kill_to_still_ms"] == {"p50": 30.0, "max": 41.0}
    assert result["reform_s"] == {"p50": None, "max": None}  # no reform trial
    assert figures([1.234, 5.678], 2) == {"p50": 3.46, "max": 5.68}


def test_bad_counts_exit_2_naming_the_flag(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli(["bench", "faults", "--trials", "-1"]) == 2
    assert "--trials, --reform-trials and --stop-trials must be >= 0" in capsys.readouterr().err
    assert cli(["bench", "faults", "--stop-trials", "-1"]) == 2
    assert "--stop-trials must be >= 0" in capsys.readouterr().err
    assert cli(["bench", "faults", "--robots", "2"]) == 2
    assert "--robots must be >= 3" in capsys.readouterr().err


@pytest.mark.live
def test_one_trial_on_three_robots_prints_every_figure_as_a_number() -> None:
    counts = ["--trials", "1", "--reform-trials", "1", "--stop-trials", "1", "--robots", "3"]
    bench = Process(["-m", "fleet", "bench", "faults", *counts])
    try:
        code = bench.proc.wait(90.0)  # the bound: ~20 s on the 2-core VM
    except subprocess.TimeoutExpired:
        bench.stop()
        pytest.fail(f"fleet bench faults took over 90 s:\n{bench.output()}")
    finally:
        bench.stop()
    out = bench.output()
    bench.close()
    assert code == 0, out
    result = json.loads(out[out.index("{") :])
    assert list(result)[: len(KEYS)] == KEYS
    assert result["trials"] == 1
    assert result["reform_trials"] == 1
    for key in KEYS[1:]:
        assert set(result[key]) == {"p50", "max"}
        for value in result[key].values():
            assert isinstance(value, float), (key, value)
            assert math.isfinite(value), (key, value)
            assert value >= 0, (key, value)
    # the missed stop: the frozen guard was named and latched, and its base never drove
    assert (result["missed_stop_trials"], result["missed_stop_drove"]) == (1, 0)
    assert (result["missed_stop_named"], result["missed_stop_latched"]) == (1, 1)


# ---- forged frame_seq ---------------------------------------------------------------------


def _track(steps: list[float]) -> Track:
    """A robot driving along x, ``steps[k]`` m between frames k and k + 1 (50 Hz)."""
    track, x = [], 0.0
    for k, step in enumerate([0.0, *steps]):
        x += step
        track.append((100.0 + k * 0.02, k * 0.02, k, (x, 0.0)))
    return track


def test_a_frame_over_which_the_robot_moved_less_than_its_commands_say_is_lost() -> None:
    speeds = dict.fromkeys(range(-1, 10), 0.2)  # 4 mm per frame
    moving = _track([0.004] * 9)
    assert frames_lost(moving, speeds, 0.0, 1e9) == 0
    held = _track([0.004] * 3 + [0.001] * 3 + [0.0] * 3)  # held by a slow forgery, then stopped
    assert frames_lost(held, speeds, 0.0, 1e9) == 6
    assert frames_lost(held, speeds, 100.0 + 5 * 0.02, 1e9) == 4  # only the frames after since
    still = dict.fromkeys(range(-1, 10), 0.0)  # told to stand: standing loses nothing
    assert frames_lost(held, still, 0.0, 1e9) == 0
    assert frames_lost(held, {}, 0.0, 1e9) == 0  # commands not heard: not judged


def test_bad_counts_of_the_forged_case_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli(["bench", "faults", "--case", "forged-frame-seq", "--trials", "0"]) == 2
    assert "--trials must be >= 1" in capsys.readouterr().err


@pytest.mark.live
def test_a_forged_frame_seq_costs_a_live_robot_no_frame() -> None:
    """Two trials (one forgery on robots/ID/cmd through the guard, one on robots/ID/base):
    the robot is moved by its later commands in every frame after each. Before the sim refused
    commands ahead of its frames, the first forgery left the robot crawling at the forged
    0.05 m/s, then stopped for good at the sim's command timeout."""
    bench = Process(
        ["-m", "fleet", "bench", "faults", "--case", "forged-frame-seq", "--trials", "2"]
    )
    try:
        code = bench.proc.wait(90.0)  # the bound: ~10 s on the 2-core VM
    except subprocess.TimeoutExpired:
        bench.stop()
        pytest.fail(f"fleet bench faults --case forged-frame-seq took over 90 s:\n{bench.output()}")
    finally:
        bench.stop()
    out = bench.output()
    bench.close()
    assert code == 0, out
    result = json.loads(out[out.index("{") :])
    assert result["case"] == "forged-frame-seq"
    assert result["trials"] == 2
    assert result["frames_lost"] == {"p50": 0, "max": 0}, out
    assert result["lost_before"]["max"] == 0, out


def test_a_reversal_between_two_frames_is_not_judged() -> None:
    """Forward at 0.2 m/s, then back at 0.2 m/s within one frame: little net motion, no loss."""
    speeds = {-1: 0.2, 0: 0.2, 1: -0.2, 2: -0.2}
    assert frames_lost(_track([0.004, 0.0, 0.004]), speeds, 0.0, 1e9) == 0
    assert frames_lost(_track([0.004, 0.004, 0.0]), speeds, 0.0, 1e9) == 1

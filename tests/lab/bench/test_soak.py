"""lab.bench.soak's pure parts: the stretched scenario, the process names, the slopes."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from fleet.config.loader import decode_scenario
from fleet.config.paths import target_positions
from lab.bench.soak import (
    looped_path,
    role,
    scenario_path,
    slope_per_hour,
    stretch,
    summarize,
    to_toml,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10: the same parser, as a package
    import tomli as tomllib


def test_a_looped_path_runs_forward_then_back_at_the_files_speed() -> None:
    path = looped_path([[0.0, 0.0, 0.0], [10.0, 2.0, 1.0]], 35.0)
    assert path == [
        [0.0, 0.0, 0.0],
        [10.0, 2.0, 1.0],
        [20.0, 0.0, 0.0],
        [30.0, 2.0, 1.0],
        [40.0, 0.0, 0.0],
    ]


def test_a_looped_path_keeps_the_knot_spacing_on_the_way_back() -> None:
    path = looped_path([[0.0, 0.0, 0.0], [2.0, 1.0, 0.0], [10.0, 3.0, 0.0]], 15.0)
    # back: the 8 s leg first, then the 2 s one
    assert [k[0] for k in path] == [0.0, 2.0, 10.0, 18.0, 20.0]
    assert [k[1] for k in path] == [0.0, 1.0, 3.0, 1.0, 0.0]


def test_a_standing_target_stays() -> None:
    assert looped_path([[0.0, 1.0, 2.0]], 50.0) == [[0.0, 1.0, 2.0], [50.0, 1.0, 2.0]]


def test_the_stretched_scenario_is_valid_and_lasts_the_soak() -> None:
    source = scenario_path("paper-test3")
    raw = tomllib.loads(source.read_text())
    text = to_toml(stretch(raw, 3660.0))
    stretched = decode_scenario(text, "soak.toml")
    original = decode_scenario(source.read_text(), str(source))
    assert stretched.duration == 3660.0
    assert (len(stretched.robots), stretched.rate) == (7, 50.0)
    assert stretched.control == original.control
    assert [r.pose for r in stretched.robots] == [r.pose for r in original.robots]
    # the file's first minute is unchanged; after 60 s the targets walk back
    for t in (0.0, 17.0, 60.0):
        assert np.allclose(target_positions(stretched, t), target_positions(original, t))
    assert np.allclose(target_positions(stretched, 90.0), target_positions(original, 30.0))
    assert np.allclose(target_positions(stretched, 3600.0), target_positions(original, 0.0))


def test_to_toml_round_trips_tables_arrays_and_strings() -> None:
    table = {
        "name": 'a "quoted" name',
        "flag": False,
        "n": 3,
        "x": 0.1,
        "list": [[1.0, 2.0], [3.0, 4.5]],
        "control": {"d": 1.5, "order": "listed"},
        "robots": [{"id": "r1", "pose": [0.0, 1.0, 2.0]}, {"id": "r2", "pose": [1.0, 1.0, 1.0]}],
    }
    assert tomllib.loads(to_toml(table)) == table


def test_an_unknown_scenario_name_is_an_error() -> None:
    with pytest.raises(FileNotFoundError, match="no-such-scenario"):
        scenario_path("no-such-scenario")


def test_each_process_of_the_fleet_is_named_from_its_command_line() -> None:
    py = "/usr/bin/python3"
    assert role([py, "-m", "fleet", "up", "s.toml", "--out", "o"]) == "fleet up"
    assert role([py, "-m", "fleet", "record", "--team", "s.toml"]) == "fleet record"
    assert role([py, "-m", "fleet", "router", "--listen", "tcp/x"]) == "router"
    assert role([py, "-m", "robot_agent", "s.toml", "--robot", "r3", "--speed", "1"]) == "agent r3"
    assert role([py, "-m", "mocap_bridge", "--source", "sim"]) == "bridge"
    assert role([py, "-m", "sim", "s.toml"]) == "sim"


def test_the_slope_is_the_least_squares_one_in_mb_per_hour() -> None:
    times = [0.0, 60.0, 120.0, 180.0]
    rss = [100.0, 100.5, 101.0, 101.5]  # 0.5 MB a minute
    assert slope_per_hour(times, rss) == pytest.approx(30.0)
    noisy = [100.0, 101.0, 100.0, 101.0]
    assert slope_per_hour(times, noisy) == pytest.approx(12.0)  # 60 MB s / 18000 s^2 * 3600
    assert np.isnan(slope_per_hour([0.0], [1.0]))


def test_summarize_drops_the_warm_up() -> None:
    samples = {"fleet up": [(0.0, 50.0), (30.0, 80.0), (60.0, 100.0), (120.0, 100.0)]}
    out = summarize(samples, warmup=60.0)
    assert out["fleet up"]["slope_mb_per_h"] == 0.0
    assert (out["fleet up"]["rss_start_mb"], out["fleet up"]["rss_end_mb"]) == (100.0, 100.0)
    assert out["fleet up"]["samples"] == 2
    assert out["fleet up"]["trace_mb"] == [100.0] * 11

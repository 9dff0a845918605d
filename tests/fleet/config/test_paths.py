"""Target paths and frame times of a scenario (fleet.config.paths)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fleet.config.loader import decode_scenario, load_scenario
from fleet.config.paths import TargetPaths, frame_count, frame_times, target_positions
from tests.fleet.config.test_schema import SCENARIO_DIR, edit

PATHS = """\
name = "paths"
duration = 20.0
rate = 10.0

[control]
d = 1.0

[[robots]]
id = "r1"
pose = [5.0, 0.0, 0.0]
[[robots]]
id = "r2"
pose = [-5.0, 0.0, 0.0]
[[robots]]
id = "r3"
pose = [0.0, 5.0, 0.0]

[[targets]]
id = "a"
path = [[0.0, 0.0, 0.0], [10.0, 10.0, -20.0]]
[[targets]]
id = "single"
path = [[5.0, 1.0, 1.0]]
[[targets]]
id = "bent"
path = [[2.0, 0.0, 0.0], [4.0, 2.0, 0.0], [8.0, 2.0, 4.0]]
"""


# ---------------------------------------------------------------------------------------------
# Target paths.


@pytest.mark.parametrize(
    ("t", "expected"),
    [
        pytest.param(-1.0, [[0, 0], [1, 1], [0, 0]], id="before-all-knots"),
        pytest.param(0.0, [[0, 0], [1, 1], [0, 0]], id="at-first-knot"),
        pytest.param(3.0, [[3, -6], [1, 1], [1, 0]], id="between-knots"),
        pytest.param(4.0, [[4, -8], [1, 1], [2, 0]], id="at-inner-knot"),
        pytest.param(6.0, [[6, -12], [1, 1], [2, 2]], id="second-segment"),
        pytest.param(9.5, [[9.5, -19], [1, 1], [2, 4]], id="after-last-of-one"),
        pytest.param(10.0, [[10, -20], [1, 1], [2, 4]], id="at-last-knot"),
        pytest.param(1e6, [[10, -20], [1, 1], [2, 4]], id="after-all-knots"),
    ],
)
def test_target_positions_interpolate_and_hold(t: float, expected: list[list[float]]) -> None:
    got = target_positions(decode_scenario(PATHS), t)
    assert got.shape == (3, 2)
    assert got.dtype == np.float64
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)


def test_single_knot_target_holds_its_position() -> None:
    paths = TargetPaths(decode_scenario(PATHS).targets)
    for t in (-5.0, 0.0, 5.0, 7.3, 100.0):
        np.testing.assert_array_equal(paths.at(t)[1], [1.0, 1.0])


def test_target_paths_match_np_interp_per_target() -> None:
    s = load_scenario(SCENARIO_DIR / "crowd.toml")
    paths = TargetPaths(s.targets)
    rng = np.random.default_rng(0)
    for t in rng.uniform(-5.0, 65.0, size=200):
        want = [
            [np.interp(t, [k[0] for k in tg.path], [k[i] for k in tg.path]) for i in (1, 2)]
            for tg in s.targets
        ]
        np.testing.assert_allclose(paths.at(float(t)), want, rtol=0, atol=1e-12)


def test_target_positions_returns_a_fresh_array() -> None:
    s = decode_scenario(PATHS)
    first = target_positions(s, 20.0)
    first[:] = 99.0
    middle = target_positions(s, 3.0)
    middle[:] = 99.0
    np.testing.assert_array_equal(target_positions(s, 20.0)[0], [10.0, -20.0])
    np.testing.assert_array_equal(target_positions(s, 3.0)[0], [3.0, -6.0])


def test_target_paths_of_is_cached_per_scenario() -> None:
    s = decode_scenario(PATHS)
    assert TargetPaths.of(s) is TargetPaths.of(s)
    assert TargetPaths.of(s).ids == ("a", "single", "bent")


def test_target_positions_rejects_nan_time() -> None:
    with pytest.raises(ValueError, match="NaN"):
        target_positions(decode_scenario(PATHS), math.nan)


# ---------------------------------------------------------------------------------------------
# Frames.


@pytest.mark.parametrize(
    ("duration", "rate", "steps"),
    [
        (60.0, 50.0, 3000),
        (10.0, 10.0, 100),
        (1.0, 3.0, 3),
        (0.7, 10.0, 7),
        (2.04, 10.0, 20),
        (1.99, 10.0, 20),
    ],
)
def test_frame_count_is_duration_times_rate_rounded(
    duration: float, rate: float, steps: int
) -> None:
    text = edit(
        "rate = 10.0", f"rate = {rate!r}", edit("duration = 10.0", f"duration = {duration!r}")
    )
    assert frame_count(decode_scenario(text)) == steps


def test_frame_times_are_k_over_rate() -> None:
    s = decode_scenario(edit("rate = 10.0", "rate = 4.0"))
    times = frame_times(s)
    assert times.shape == (40,)
    assert times[0] == 0.0
    assert times[1] == 0.25
    assert times[-1] == pytest.approx(39 / 4.0)
    assert times[-1] < s.duration

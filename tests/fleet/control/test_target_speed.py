"""Each target's speed bound from its last frames: the mean speed over the window plus the
allowance, never above the cap, and the cap for a target without a window of history."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fleet.control.target_speed import ALLOWANCE, WINDOW, TargetSpeeds

RATE = 50.0
CAP = 0.3


def walk(speeds: TargetSpeeds, speed: float, steps: int, start: float = 0.0) -> list[float]:
    """Feed one target walking along x at ``speed`` m/s for ``steps`` frames; the last bound."""
    out: list[float] = []
    for k in range(steps):
        t = start + k / RATE
        out = speeds.update(t, [[speed * t, 0.0]])
    return out


def test_a_new_target_gets_the_cap_until_it_has_a_window_of_history() -> None:
    speeds = TargetSpeeds(CAP)
    frames = math.ceil(WINDOW * RATE)  # the first frame a window after the first
    assert walk(speeds, 0.05, frames) == [CAP]  # 0.24 s of history
    assert speeds.update(frames / RATE, [[0.05 * frames / RATE, 0.0]]) == [
        pytest.approx(0.05 + ALLOWANCE)
    ]


def test_a_walking_target_is_bounded_by_its_speed_plus_the_allowance_and_never_above_the_cap() -> (
    None
):
    for speed in (0.0, 0.08, 0.2):
        assert walk(TargetSpeeds(CAP), speed, 100) == [pytest.approx(speed + ALLOWANCE)]
    assert walk(TargetSpeeds(CAP), 0.28, 100) == [CAP]  # 0.33 m/s measured: capped


def test_a_target_missing_from_a_frame_or_a_stamp_that_goes_back_starts_over() -> None:
    speeds = TargetSpeeds(CAP)
    ids = ["a", "b"]
    for k in range(60):
        t = k / RATE
        bounds = speeds.update(t, [[0.0, 0.0], [0.1 * t, 0.0]], ids)
    assert bounds == [pytest.approx(ALLOWANCE), pytest.approx(0.1 + ALLOWANCE)]
    # "a" is not in the next frame: when it comes back it has no history.
    speeds.update(60 / RATE, [[0.1 * 60 / RATE, 0.0]], ["b"])
    assert speeds.update(61 / RATE, [[0.0, 0.0], [0.1 * 61 / RATE, 0.0]], ids) == [
        CAP,
        pytest.approx(0.1 + ALLOWANCE),
    ]
    # A restarted source: every history is forgotten.
    assert speeds.update(0.5, [[0.0, 0.0], [0.05, 0.0]], ids) == [CAP, CAP]


def test_targets_are_rows_by_index_without_ids_and_ids_must_match_the_rows() -> None:
    speeds = TargetSpeeds(CAP)
    assert speeds.update(0.0, [[0.0, 0.0, 0.3], [1.0, 1.0, 0.2]]) == [CAP, CAP]
    with pytest.raises(ValueError, match="1 ids for 2 targets"):
        speeds.update(0.1, [[0.0, 0.0], [1.0, 1.0]], ["a"])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"speed_max": -0.1}, "speed_max must be finite and >= 0"),
        ({"speed_max": math.nan}, "speed_max must be finite and >= 0"),
        ({"speed_max": CAP, "allowance": -1.0}, "allowance must be finite and >= 0"),
        ({"speed_max": CAP, "window": 0.0}, "window must be finite and > 0"),
    ],
)
def test_bad_parameters_are_refused_by_name(kwargs: dict[str, float], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        TargetSpeeds(**kwargs)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.floats(0.0, 0.4), min_size=30, max_size=120),
    st.floats(-math.pi, math.pi),
)
def test_the_bound_covers_the_mean_speed_over_the_window_and_stays_within_the_cap(
    steps: list[float], heading: float
) -> None:
    # A target whose speed changes every frame: the bound is always at least its mean speed
    # over the last window (what the guarantee in docs/safety.md assumes) and at most the cap.
    speeds = TargetSpeeds(CAP)
    x = y = 0.0
    history = [(0.0, 0.0, 0.0)]
    speeds.update(0.0, [[x, y]])
    for k, v in enumerate(steps, start=1):
        t = k / RATE
        x += v / RATE * math.cos(heading)
        y += v / RATE * math.sin(heading)
        history.append((t, x, y))
        (bound,) = speeds.update(t, [[x, y]])
        assert 0.0 <= bound <= CAP
        old = [h for h in history if t - h[0] >= WINDOW]
        if not old:
            assert bound == CAP
            continue
        t0, x0, y0 = old[-1]
        mean = math.hypot(x - x0, y - y0) / (t - t0)
        assert bound >= min(mean, CAP) - 1e-12

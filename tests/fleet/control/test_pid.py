"""PID on u_i: frame-stamped time steps, anti-windup and derivative filter."""

from __future__ import annotations

import math

import pytest

from fleet.control.params import Gains
from fleet.control.pid import PidState, pid_step


def test_first_step_is_proportional_only() -> None:
    gains = Gains(kp=2.0, ki=1.0, kd=1.0, i_max=math.inf, d_tau=0.0)
    out, terms, state = pid_step(gains, PidState(), (1.0, -0.5), stamp=3.0)
    assert out == pytest.approx((2.0, -1.0))
    assert terms.i == (0.0, 0.0)
    assert terms.d == (0.0, 0.0)
    assert state.stamp == 3.0


def test_integral_and_derivative_use_frame_stamps() -> None:
    gains = Gains(kp=0.0, ki=1.0, kd=1.0, i_max=math.inf, d_tau=0.0)
    _, _, state = pid_step(gains, PidState(), (1.0, 0.0), stamp=10.0)
    _, terms, state = pid_step(gains, state, (3.0, 1.0), stamp=10.5)
    assert terms.i == pytest.approx((1.5, 0.5))  # backward Euler: u * dt
    assert terms.d == pytest.approx((4.0, 2.0))  # (3 - 1) / 0.5, (1 - 0) / 0.5


def test_integral_norm_is_bounded() -> None:
    gains = Gains(kp=0.0, ki=1.0, kd=0.0, i_max=0.5, d_tau=0.0)
    state = PidState()
    for k in range(100):
        _, terms, state = pid_step(gains, state, (3.0, 4.0), stamp=0.1 * k)
    assert math.hypot(*state.integral) == pytest.approx(0.5)
    assert terms.i == pytest.approx((0.3, 0.4))


def test_stale_or_reordered_frame_changes_no_state() -> None:
    gains = Gains(kp=1.0, ki=1.0, kd=1.0, i_max=math.inf, d_tau=0.0)
    _, _, state = pid_step(gains, PidState(), (1.0, 1.0), stamp=1.0)
    _, _, state = pid_step(gains, state, (2.0, 1.0), stamp=2.0)
    _, _, again = pid_step(gains, state, (9.0, 9.0), stamp=1.5)
    assert again == state


def test_derivative_filter_is_first_order_low_pass() -> None:
    gains = Gains(kp=0.0, ki=0.0, kd=1.0, i_max=math.inf, d_tau=0.3)
    _, _, state = pid_step(gains, PidState(), (0.0, 0.0), stamp=0.0)
    _, terms, _ = pid_step(gains, state, (0.1, 0.0), stamp=0.1)
    # raw derivative 1.0 m/s, alpha = 0.1 / (0.3 + 0.1)
    assert terms.d == pytest.approx((0.25, 0.0))

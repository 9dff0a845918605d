"""PID on the configuration error u_i (eqs. 11-12), timed by frame stamps, never the wall clock.

The integral is bounded in norm (anti-windup) and the derivative is low-pass filtered with a
first-order filter of time constant ``d_tau``, so that jumps of u_i (a target entering or
leaving the hull moves q_c at once) don't reach the wheels as spikes.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from fleet.geometry import Point

_ZERO: Point = (0.0, 0.0)


class PidGains(NamedTuple):
    kp: float  # 1/s
    ki: float  # 1/s^2
    kd: float  # dimensionless
    i_max: float  # m*s, bound on the integral's norm; math.inf for none
    d_tau: float  # s, derivative filter time constant; 0 for the raw difference


class PidState(NamedTuple):
    """Everything the PID remembers between frames; the initial state is ``PidState()``."""

    stamp: float | None = None  # s, frame time of the previous step
    error: Point = _ZERO  # u_i of the previous step
    integral: Point = _ZERO  # m*s
    derivative: Point = _ZERO  # m/s, filtered


class PidTerms(NamedTuple):
    """The three addends of v_i (eq. 11), each a 2-vector in m/s."""

    p: Point
    i: Point
    d: Point


def _clamp_norm(v: Point, bound: float) -> Point:
    norm = math.hypot(v[0], v[1])
    if norm <= bound:
        return v
    k = bound / norm
    return (v[0] * k, v[1] * k)


def pid_step(
    gains: PidGains, state: PidState, error: Point, stamp: float
) -> tuple[Point, PidTerms, PidState]:
    """One PID update: returns v_i, its P/I/D terms and the next state.

    The time step is ``stamp - state.stamp``. The first call, or a frame that is not newer
    than the last (a duplicate or reordered frame), integrates and differentiates nothing.
    """
    integral = state.integral
    derivative = state.derivative
    dt = 0.0 if state.stamp is None else stamp - state.stamp
    if dt > 0.0:
        integral = _clamp_norm(
            (integral[0] + error[0] * dt, integral[1] + error[1] * dt), gains.i_max
        )
        raw = ((error[0] - state.error[0]) / dt, (error[1] - state.error[1]) / dt)
        alpha = dt / (gains.d_tau + dt)
        derivative = (
            derivative[0] + alpha * (raw[0] - derivative[0]),
            derivative[1] + alpha * (raw[1] - derivative[1]),
        )
    terms = PidTerms(
        p=(gains.kp * error[0], gains.kp * error[1]),
        i=(gains.ki * integral[0], gains.ki * integral[1]),
        d=(gains.kd * derivative[0], gains.kd * derivative[1]),
    )
    output = (
        terms.p[0] + terms.i[0] + terms.d[0],
        terms.p[1] + terms.i[1] + terms.d[1],
    )
    newer = state.stamp is None or dt > 0.0
    next_state = PidState(
        stamp=stamp if newer else state.stamp,
        error=error if newer else state.error,
        integral=integral,
        derivative=derivative,
    )
    return output, terms, next_state

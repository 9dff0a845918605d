"""PID on the configuration error u_i (eqs. 11-12), timed by frame stamps, never the wall clock.

The integral is bounded in norm (anti-windup) and the derivative is low-pass filtered with a
first-order filter of time constant ``d_tau``, so that jumps of u_i (a target entering or
leaving the hull moves q_c at once) don't reach the wheels as spikes.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from fleet.control.geometry import Point
from fleet.control.params import Gains

_ZERO: Point = (0.0, 0.0)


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


def pid_step(
    gains: Gains, state: PidState, error: Point, stamp: float
) -> tuple[Point, PidTerms, PidState]:
    """One PID update: returns v_i, its P/I/D terms and the next state. Of the ``gains`` it
    reads ``kp``, ``ki``, ``kd``, ``i_max`` and ``d_tau`` (``kv`` and ``kw`` are the unicycle
    mapping's).

    The time step is ``stamp - state.stamp``. The first call, or a frame that is not newer
    than the last (a duplicate or reordered frame), integrates and differentiates nothing
    and leaves the state as it was.
    """
    ex, ey = error
    ix, iy = state.integral
    dx, dy = state.derivative
    newer = state.stamp is None
    if state.stamp is not None:
        dt = stamp - state.stamp
        if dt > 0.0:
            newer = True
            ix += ex * dt
            iy += ey * dt
            norm = math.hypot(ix, iy)
            if norm > gains.i_max:  # anti-windup: bound the norm, keep the direction
                ix *= gains.i_max / norm
                iy *= gains.i_max / norm
            alpha = dt / (gains.d_tau + dt)  # first-order low-pass of the raw difference
            px, py = state.error
            dx += alpha * ((ex - px) / dt - dx)
            dy += alpha * ((ey - py) / dt - dy)
    kp, ki, kd = gains.kp, gains.ki, gains.kd
    terms = PidTerms((kp * ex, kp * ey), (ki * ix, ki * iy), (kd * dx, kd * dy))
    output = (kp * ex + ki * ix + kd * dx, kp * ey + ki * iy + kd * dy)
    if not newer:
        return output, terms, state
    return output, terms, PidState(stamp, error, (ix, iy), (dx, dy))

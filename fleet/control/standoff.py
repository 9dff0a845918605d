"""Stand-offs of the safety filter, and the rule that ends them (pure: numbers in, numbers out).

Two robots that face each other across their pair constraints (docs/safety.md) can stand still
for good: each one's command is projected on the line of the pair's half-plane, which is
square to the line joining them, and nothing pushes either sideways. A ring of robots that must
swap sides meets the same in the middle. The filter alone cannot tell a stand-off from a robot
that waits for a good reason, so the rule looks at the robot's own progress:

- :class:`Progress` is the little state one agent keeps: the distance to its goal (|u_i|, the
  law's error, eq. 3) when it last came :data:`PROGRESS_M` nearer, and the frame stamp of then;
  :func:`progress` updates it on every filtered step (a pure function: the caller carries it,
  as it carries the PID state and :class:`fleet.control.occlusion.LastSeen`);
- a robot is *stalled* (:func:`stalled`) when that was :data:`STALL_S` s ago or more and it is
  still more than :data:`FAR_M` from its goal;
- when a stalled robot's filtered command lies on a robot-pair half-plane (the pair binds), the
  filter runs again on the law's look-ahead velocity turned by :data:`BIAS` clockwise
  (:func:`turn_right`): the right-hand rule, the same handedness for every robot. A robot that
  meets another head-on slides to its right, the other to its own right, and they pass left
  side to left side; a ring's robots turn the middle into a roundabout.

The rule changes the law's command, never a constraint: the filter's guarantees
(docs/safety.md) hold as they are. It acts only while the filter has already changed the command
and progress has stopped, so a run whose filter never acts (the paper's eight) is unchanged.
"""

from __future__ import annotations

import math
from typing import NamedTuple

STALL_S = 2.0  # s without progress before the rule acts
PROGRESS_M = 0.05  # m nearer the goal that counts as progress
FAR_M = 0.3  # m: a robot nearer its goal than this is at it, not stalled (report's stuck too)
BIAS = math.pi / 4  # rad: the clockwise turn of the law's look-ahead velocity while stalled


class Progress(NamedTuple):
    """An agent's progress towards its goal: the distance (m) when it last came
    :data:`PROGRESS_M` nearer, and the frame stamp (s) of then."""

    distance: float
    since: float


def progress(state: Progress | None, stamp: float, distance: float) -> Progress:
    """The state after a step ``distance`` m from the goal at ``stamp`` s: it starts over on
    the first step (``state`` None), on a stamp that goes back, and when the robot came
    :data:`PROGRESS_M` nearer than it was then."""
    if state is None or stamp < state.since or distance <= state.distance - PROGRESS_M:
        return Progress(distance, stamp)
    return state


def stalled(state: Progress, stamp: float, distance: float) -> bool:
    """Whether a robot ``distance`` m from its goal at ``stamp`` has made no progress for
    :data:`STALL_S` s or more while farther than :data:`FAR_M` from it."""
    return distance > FAR_M and stamp - state.since >= STALL_S


def turn_right(v: float, w: float, lookahead: float) -> tuple[float, float]:
    """The unicycle command whose look-ahead velocity (``lookahead`` m ahead) is that of
    ``(v, w)`` turned clockwise by :data:`BIAS`. In the robot's own frame the look-ahead
    velocity is ``(v, l w)``, and a turn is the same in any frame, so no heading is needed."""
    cb, sb = math.cos(BIAS), math.sin(BIAS)
    lw = lookahead * w
    return cb * v + sb * lw, (-sb * v + cb * lw) / lookahead

"""One agent's control step: frame in, unicycle command out (Fig. 2 of the paper).

The step composes the pure pieces: target hull and its center q_c, the team rotation R from
the Kabsch alignment, the exit point g_i and scale s_i, the error u_i, the PID and the unicycle
mapping. It is a pure function of (PID state, frame): the lockstep evaluator and the
robot-agent process call exactly this code, each agent with its own s_i and PID state and the
R it computes from the same frame as every other agent.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol, TypedDict

from fleet.control.formation import (
    Aligner,
    Mask,
    Rows,
    center_scale,
    configuration_error,
    hull_scale,
    reference_positions,
    rotate,
)
from fleet.control.geometry import Point, convex_hull, hull_center, ray_exit
from fleet.control.params import ControlParams
from fleet.control.pid import PidGains, PidState, PidTerms, pid_step
from fleet.control.unicycle import unicycle_command

_NUMBER = (float, int)


class StepResult(NamedTuple):
    """The command and the internals of one step, all in world coordinates (m, rad, m/s)."""

    v: float
    w: float
    velocity: Point  # v_i of eq. 11, before the unicycle mapping
    u: Point  # u_i, eq. 3
    s: float  # s_i, eq. 10
    g: Point  # g_i, exit point of the ray q_c -> robot
    desired: Point  # q_c - s_i R (q*_c - q*_i)
    center: Point  # q_c
    a_rot: float  # eq. 8
    pid: PidTerms


class StepNumbers(TypedDict):
    """A step's numbers by the names of the agent's telemetry, in its order: each a plain float
    or a pair of them, so ``Telemetry(..., **step_numbers(result))`` (fleet.wire.messages)
    takes them as they are, and mypy checks that the names and types match."""

    v: float
    w: float
    u: Point
    s: float
    g: Point
    desired: Point
    center: Point
    a_rot: float
    pid_p: Point
    pid_i: Point
    pid_d: Point


def step_numbers(result: StepResult) -> StepNumbers:
    """The one place a :class:`StepResult`'s fields are matched to the telemetry's.

    The robot-agent publishes them, and a lockstep run's recording logs the same numbers
    (``fleet.viz.recording.log_trace``). ``velocity`` (v_i before the unicycle mapping) is not
    in the telemetry.
    """
    pid = result.pid
    return StepNumbers(
        v=float(result.v),
        w=float(result.w),
        u=_pair(result.u),
        s=float(result.s),
        g=_pair(result.g),
        desired=_pair(result.desired),
        center=_pair(result.center),
        a_rot=float(result.a_rot),
        pid_p=_pair(pid.p),
        pid_i=_pair(pid.i),
        pid_d=_pair(pid.d),
    )


def _pair(p: Point) -> Point:
    """As plain floats: msgspec encodes ``float`` only, not NumPy scalars."""
    return (float(p[0]), float(p[1]))


class AgentStep(Protocol):
    def __call__(
        self,
        state: PidState,
        stamp: float,
        robots: Rows,
        targets: Rows,
        present: Mask | None = None,
    ) -> tuple[StepResult, PidState]: ...


def surface_point(hull: list[Point], center: Point, robot: Point, fallback: Point) -> Point:
    """g_i along q_c -> robot; along ``fallback`` when the robot sits exactly on q_c."""
    direction = (robot[0] - center[0], robot[1] - center[1])
    if direction == (0.0, 0.0):
        direction = fallback
    return ray_exit(hull, center, direction)


def _check_rows(name: str, data: Rows, width: int, n: int | None) -> None:
    """Raise unless ``data`` is ``n`` rows (or at least one) of ``width`` numbers.

    Only the count and the first row are looked at, so the check costs the same for any team.
    """
    try:
        ok = (
            (len(data) == n if n is not None else len(data) > 0)
            and len(data[0]) == width
            and isinstance(data[0][0], _NUMBER)
        )
    except (TypeError, IndexError):  # a flat list of numbers, or no rows
        ok = False
    if not ok:
        want = f"({n if n is not None else 'n_t >= 1'}, {width})"
        first = f", the first {data[0]!r}" if len(data) else ""
        raise ValueError(f"agent step: {name} must have shape {want}, got {len(data)} rows{first}")


def make_agent_step(params: ControlParams, n_robots: int, index: int) -> AgentStep:
    """Bind parameters, team size and this robot's place (0-based) in the ordered robot list.

    The returned step takes (state, frame stamp s, robot poses (n_robots, 3) as x, y, theta in
    the robot-list order, target positions (n_t, 2), and optionally which robots the frame
    has: the rows of absent ones are ignored) and returns (result, next state). This robot
    itself must be present.
    """
    if n_robots < 3:
        raise ValueError(f"make_agent_step: the formation needs at least 3 robots, got {n_robots}")
    if not 0 <= index < n_robots:
        raise ValueError(f"make_agent_step: index must be in [0, {n_robots}), got {index}")
    reference = reference_positions(n_robots, params.d0)
    aligner = Aligner(reference)
    ref_center = reference.mean(axis=0)
    offset: Point = (
        float(ref_center[0] - reference[index, 0]),
        float(ref_center[1] - reference[index, 1]),
    )  # q*_c - q*_i
    ref_norm = math.hypot(*offset)
    g = params.gains
    pid_gains = PidGains(g.kp, g.ki, g.kd, g.i_max, g.d_tau)
    use_hull = params.method == "hull"
    fixed_scale = center_scale(params.center_radius, ref_norm)
    d, kv, kw, v_max, w_max = params.d, g.kv, g.kw, params.v_max, params.w_max

    def step(
        state: PidState,
        stamp: float,
        robots: Rows,
        targets: Rows,
        present: Mask | None = None,
    ) -> tuple[StepResult, PidState]:
        _check_rows("robots", robots, 3, n_robots)
        _check_rows("targets", targets, 2, None)
        hull = convex_hull(targets)
        center = hull_center(hull)
        if present is None:
            a_rot = aligner.angle(robots)
        else:  # some robots are not in this frame: align the visible ones
            a_rot = aligner.angle_of_subset(robots, present)
        x, y, theta = robots[index][:3]
        robot = (x, y)
        rotated = rotate(a_rot, offset)  # R (q*_c - q*_i)
        # Fallback direction at q_c: toward this robot's own goal, R (q*_i - q*_c).
        g_i = surface_point(hull, center, robot, (-rotated[0], -rotated[1]))
        s = hull_scale(center, g_i, d, ref_norm) if use_hull else fixed_scale
        u = configuration_error(center, robot, s, rotated)
        velocity, terms, next_state = pid_step(pid_gains, state, u, stamp)
        v, w = unicycle_command(velocity, theta, kv, kw, v_max, w_max)
        desired = (x + u[0], y + u[1])
        return (
            StepResult(v, w, velocity, u, s, g_i, desired, center, a_rot, terms),
            next_state,
        )

    return step

"""One agent's control step: frame in, unicycle command out (Fig. 2 of the paper).

The step composes the pure pieces: target hull and its center q_c, the team rotation R from
the Kabsch alignment, the exit point g_i and scale s_i, the error u_i, the PID and the unicycle
mapping; then, when it is on, the safety filter (:mod:`fleet.control.safety`), which changes the
command as little as it can to keep every contact away. It is a pure function of (PID state,
frame): the lockstep evaluator and the robot-agent process call exactly this code, each agent
with its own s_i and PID state and the R it computes from the same frame as every other agent.

The details are in docs/control.md, "`fleet/control/agent.py`".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple, Protocol, TypedDict

from fleet.control.formation import (
    Aligner,
    Mask,
    Rows,
    active_reference,
    center_scale,
    configuration_error,
    hull_scale,
    reference_positions,
    rotate,
)
from fleet.control.geometry import Point, convex_hull, grown_exit, hull_center, ray_exit
from fleet.control.occlusion import Ghost
from fleet.control.params import ControlParams, Order
from fleet.control.pid import PidState, PidTerms, pid_step
from fleet.control.robots import WAFFLE_PI
from fleet.control.safety import SafetyFilter
from fleet.control.shared import StepShare
from fleet.control.standoff import (
    FAR_M,
    YIELD_S,
    Progress,
    around_distance,
    around_sense,
    around_waypoint,
    away,
    giving_way,
    goes_around,
    group_between,
    in_notch,
    keep_distance,
    on_the_right,
    ring_point,
    stalled,
    toward,
    turn_right,
    yields_to,
)
from fleet.control.standoff import progress as next_progress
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
    safety_active: bool = False  # the filter changed the law's command
    safety_infeasible: bool = False  # no command met every constraint: the least violation
    safety_dv: float = 0.0  # m/s, the filter's correction: v - the law's v
    safety_dw: float = 0.0  # rad/s, w - the law's w
    safety_slack: float = 0.0  # m/s, the largest constraint violation the filter chose
    progress: Progress | None = None  # the stand-off rule's state after this step (filter on)
    standoff: bool = False  # the stand-off rule turned the law's command (fleet.control.standoff)
    around: bool = False  # the robot goes around the group (fleet.control.standoff)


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
    safety_active: bool
    safety_infeasible: bool
    safety_dv: float
    safety_dw: float
    safety_slack: float


def step_numbers(result: StepResult) -> StepNumbers:
    """The one place a :class:`StepResult`'s fields are matched to the telemetry's.

    The robot-agent publishes them, and a lockstep run's recording logs the same numbers
    (``lab.viz.recording.log_trace``). ``velocity`` (v_i before the unicycle mapping) is not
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
        safety_active=bool(result.safety_active),
        safety_infeasible=bool(result.safety_infeasible),
        safety_dv=float(result.safety_dv),
        safety_dw=float(result.safety_dw),
        safety_slack=float(result.safety_slack),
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
        active: Mask | None = None,
        *,
        ghosts: Sequence[Ghost] = (),
        target_speeds: Sequence[float] | None = None,
        progress: Progress | None = None,
    ) -> tuple[StepResult, PidState]: ...


CACHED_FORMATIONS = 64  # active sets whose formation one step keeps (a bound on its memory)


class Formation(NamedTuple):
    """This robot's part of the formation of one active set, built once per set."""

    members: tuple[int, ...]  # the active robots, in robot-list order
    aligner: Aligner | None  # Kabsch over the members; None when this robot is alone
    offset: Point  # q*_c - q*_i of this robot in the k-robot reference
    ref_norm: float  # ||q*_c - q*_i||
    fixed_scale: float  # s_i of method = "center"


def active_formation(
    params: ControlParams, active: Mask, index: int, slots: Sequence[int] | None
) -> Formation:
    """Robot ``index``'s formation when only the ``active`` robots form it (Sec. IV with n = k).

    The reference is :func:`~fleet.control.formation.active_reference`: the k-robot circle in
    the slot order, the same in every agent for the same mask. With one robot active the
    reference is one point and eq. 10 is undefined (q*_c = q*_i): the circle's centre is taken
    as q*_c, so the offset is -q*_1, and the step turns it toward the robot itself (the lone
    robot keeps d on its own ray).
    """
    reference = active_reference(active, params.d0, slots)
    members = tuple(j for j, a in enumerate(active) if a)
    own = members.index(index)
    if len(members) == 1:
        center = (0.0, 0.0)  # the circle's centre
        aligner = None
    else:
        mean = reference.mean(axis=0)
        center = (float(mean[0]), float(mean[1]))
        aligner = Aligner(reference)
    offset = (center[0] - float(reference[own, 0]), center[1] - float(reference[own, 1]))
    ref_norm = math.hypot(*offset)
    return Formation(
        members, aligner, offset, ref_norm, center_scale(params.center_radius, ref_norm)
    )


def lone_angle(offset: Point, center: Point, robot: Point) -> float:
    """a_rot that turns R (q*_c - q*_i) = R ``offset`` to point from ``robot`` to ``center``:
    the lone robot's goal stays on the ray from q_c through it (+x of q_c if it is on q_c)."""
    dx, dy = robot[0] - center[0], robot[1] - center[1]
    toward = math.atan2(dy, dx) if (dx, dy) != (0.0, 0.0) else 0.0
    return toward - math.atan2(-offset[1], -offset[0])


def surface_point(hull: list[Point], center: Point, robot: Point, fallback: Point) -> Point:
    """g_i along q_c -> robot; along ``fallback`` when the robot sits exactly on q_c."""
    direction = (robot[0] - center[0], robot[1] - center[1])
    if direction == (0.0, 0.0):
        direction = fallback
    return ray_exit(hull, center, direction)


def _check_rows(name: str, data: Rows, width: int, n: int | None, extra: int = 0) -> None:
    """Raise unless ``data`` is ``n`` rows (or at least one) of ``width`` numbers (up to
    ``width + extra``).

    Only the count and the first row are looked at, so the check costs the same for any team.
    """
    try:
        ok = (
            (len(data) == n if n is not None else len(data) > 0)
            and width <= len(data[0]) <= width + extra
            and isinstance(data[0][0], _NUMBER)
        )
    except (TypeError, IndexError):  # a flat list of numbers, or no rows
        ok = False
    if not ok:
        cols = f"{width}" if not extra else f"{width}..{width + extra}"
        want = f"({n if n is not None else 'n_t >= 1'}, {cols})"
        first = f", the first {data[0]!r}" if len(data) else ""
        raise ValueError(f"agent step: {name} must have shape {want}, got {len(data)} rows{first}")


def angular_slots(robots: Rows, center: Point) -> tuple[int, ...]:
    """The formation slot of each robot for ``order = "angular"``: the cyclic order in which the
    robots stand around ``center`` (q_c), so that no robot has to cross the group or another
    robot to reach its slot. ``slots[k]`` is the index in :func:`reference_positions` (counter-
    clockwise) of robot ``k``; ties in angle go by list order. Pure, so every agent that reads
    the same frame assigns the same slots."""
    cx, cy = center
    angles = [math.atan2(r[1] - cy, r[0] - cx) for r in robots]
    ranked = sorted(range(len(robots)), key=lambda k: (angles[k], k))
    slots = [0] * len(robots)
    for rank, k in enumerate(ranked):
        slots[k] = rank
    return tuple(slots)


def first_frame_slots(order: Order, robots: Rows, targets: Rows) -> tuple[int, ...] | None:
    """The slots for ``order`` from the first frame: the robots' cyclic order around q_c for
    ``"angular"``, None (the list order) for ``"listed"``."""
    if order == "listed":
        return None
    return angular_slots(robots, hull_center(convex_hull(targets)))


def make_agent_step(
    params: ControlParams,
    n_robots: int,
    index: int,
    *,
    slots: Sequence[int] | None = None,
    body_radii: Sequence[float] | None = None,
    share: StepShare | None = None,
) -> AgentStep:
    """Bind parameters, team size and this robot's place (0-based) in the ordered robot list.

    The returned step takes (state, frame stamp s, robot poses (n_robots, 3) as x, y, theta in
    the robot-list order, target positions (n_t, 2), or (n_t, 3) with each target's body
    radius, optionally which robots the frame has: the rows of absent ones are ignored, and
    optionally which robots are active) and returns (result, next state). This robot itself
    must be present, and active.

    ``active`` (None: every robot, the paper's law as it is) says which robots form the
    formation: the k active ones take the k-robot reference in slot order
    (:func:`active_formation`, built once per set and kept), the Kabsch rotation is taken over
    the active robots that are present, and the inactive ones that are present stay in the
    safety filter as the bodies they are. A mask with every robot active is the same as None,
    bit for bit.

    ``ghosts`` are the robots the frame lacks, where they may be
    (:class:`fleet.control.occlusion.LastSeen`): each one stays in the safety filter as a disc
    at its last valid pose that grows at its ``v_max``. They change nothing without the filter.
    ``target_speeds`` (m/s, one per target row; :class:`fleet.control.target_speed.TargetSpeeds`)
    bound each target's speed in the filter (never above ``target_speed_max``); None: every
    target at ``target_speed_max``. The law never uses them.

    ``progress`` is the stand-off rule's state (:mod:`fleet.control.standoff`): the caller
    passes the ``progress`` of this agent's previous result (None at the start and whenever the
    PID starts over), as it passes the PID state. With the filter on, a robot stalled far from
    its goal whose filtered command lies on a contact's constraint is filtered again from the
    law's command turned to its right (``standoff`` in the result).

    ``slots`` gives each robot its place on the reference circle (:func:`angular_slots`); the
    default is the list order, the paper's. ``body_radii`` are the robots' body radii (m), for
    the safety filter; the default is a Waffle Pi's for every robot.

    ``share`` (a host's agents, robot_agent/host.py): the hull, q_c and the formation's Kabsch
    angle are taken from it, as the first of the host's agents to step on a frame computed
    them; the same numbers, bit for bit, as computed here.

    Long because the step is a closure over what is bound here: it reads the parameters as
    local names, with no attribute look-up or call to unpack them on each frame.
    """
    if n_robots < 3:
        raise ValueError(f"make_agent_step: the formation needs at least 3 robots, got {n_robots}")
    if not 0 <= index < n_robots:
        raise ValueError(f"make_agent_step: index must be in [0, {n_robots}), got {index}")
    reference = reference_positions(n_robots, params.d0)
    if slots is not None:
        if sorted(slots) != list(range(n_robots)):
            raise ValueError(
                f"make_agent_step: slots must be a permutation of 0..{n_robots - 1}, got {slots}"
            )
        reference = reference[list(slots)]
    aligner = Aligner(reference)
    ref_center = reference.mean(axis=0)
    offset: Point = (
        float(ref_center[0] - reference[index, 0]),
        float(ref_center[1] - reference[index, 1]),
    )  # q*_c - q*_i
    ref_norm = math.hypot(*offset)
    gains = params.gains
    method = params.method
    fixed_scale = center_scale(params.center_radius, ref_norm)
    d, kv, kw, v_max, w_max = params.d, gains.kv, gains.kw, params.v_max, params.w_max
    radii = body_radii if body_radii is not None else [WAFFLE_PI.body_radius] * n_robots
    if len(radii) != n_robots:
        raise ValueError(f"make_agent_step: expected {n_robots} body radii, got {len(radii)}")
    safety = (
        None if params.safety is None else SafetyFilter(params.safety, radii, index, v_max, w_max)
    )
    formations: dict[tuple[bool, ...], Formation] = {}
    slot_list = None if slots is None else list(slots)

    def formation_of(active: Mask) -> Formation:
        key = tuple(bool(a) for a in active)
        cached = formations.get(key)
        if cached is None:
            if len(key) != n_robots:
                raise ValueError(
                    f"agent step: active must have shape ({n_robots},), got {len(key)}"
                )
            if not key[index]:
                raise ValueError(f"agent step: robot {index} is not active")
            if len(formations) >= CACHED_FORMATIONS:
                formations.clear()
            cached = formations[key] = active_formation(params, key, index, slot_list)
        return cached

    def step(
        state: PidState,
        stamp: float,
        robots: Rows,
        targets: Rows,
        present: Mask | None = None,
        active: Mask | None = None,
        *,
        ghosts: Sequence[Ghost] = (),
        target_speeds: Sequence[float] | None = None,
        progress: Progress | None = None,
    ) -> tuple[StepResult, PidState]:
        """One frame of the law, the filter and the stand-off rule (see above). Long because
        it runs on every frame of every agent: one flat body, no call per stage beyond the
        law's own functions (``fleet bench control`` measures it)."""
        _check_rows("robots", robots, 3, n_robots)
        _check_rows("targets", targets, 2, None, extra=1)
        if share is None:
            hull = convex_hull(targets)
            center = hull_center(hull)
        else:
            hull, center = share.hull(targets)
        x, y, theta = robots[index][:3]
        robot = (x, y)
        if active is not None and all(active) and len(active) == n_robots:
            active = None  # every robot: the paper's formation, bit for bit
        if active is None:
            own_offset, own_norm, own_fixed = offset, ref_norm, fixed_scale
            if share is not None:
                a_rot = share.angle(aligner, robots, present)
            elif present is None:
                a_rot = aligner.angle(robots)
            else:  # some robots are not in this frame: align the visible ones
                a_rot = aligner.angle_of_subset(robots, present)
        else:
            f = formation_of(active)
            own_offset, own_norm, own_fixed = f.offset, f.ref_norm, f.fixed_scale
            if f.aligner is None:
                a_rot = lone_angle(own_offset, center, robot)
            else:
                rows = [robots[j] for j in f.members]
                seen = None if present is None else [bool(present[j]) for j in f.members]
                if seen is None or all(seen):
                    a_rot = f.aligner.angle(rows)
                else:
                    a_rot = f.aligner.angle_of_subset(rows, seen)
        rotated = rotate(a_rot, own_offset)  # R (q*_c - q*_i)
        # Fallback direction at q_c: toward this robot's own goal, R (q*_i - q*_c).
        g_i = surface_point(hull, center, robot, (-rotated[0], -rotated[1]))
        if method == "hull":
            s = hull_scale(center, g_i, d, own_norm)
        elif method == "clearance":  # the same ray, where it is d from the hull polygon
            direction = (x - center[0], y - center[1])
            if direction == (0.0, 0.0):
                direction = (-rotated[0], -rotated[1])
            goal = grown_exit(hull, center, direction, d)
            s = math.hypot(goal[0] - center[0], goal[1] - center[1]) / own_norm
        else:
            s = own_fixed
        u = configuration_error(center, robot, s, rotated)
        velocity, terms, next_state = pid_step(gains, state, u, stamp)
        v, w = unicycle_command(velocity, theta, kv, kw, v_max, w_max)
        desired = (x + u[0], y + u[1])
        if safety is None:
            return (
                StepResult(v, w, velocity, u, s, g_i, desired, center, a_rot, terms),
                next_state,
            )
        if target_speeds is not None and len(target_speeds) != len(targets):
            raise ValueError(
                f"agent step: {len(target_speeds)} target speeds for {len(targets)} targets"
            )
        law_v, law_w = v, w
        distance = math.hypot(u[0], u[1])
        # Around the group (fleet.control.standoff): from when the group is in the way to the
        # goal's place on the ring, until it no longer is and the goal is near along the ring.
        # Not for method = "center", whose fixed radius may put the goal in the group.
        keep = keep_distance(d, safety.target_contact)
        sense = 0 if progress is None else progress.around
        if method != "center":
            ring = ring_point(hull, center, desired, d, method == "clearance")
            if sense and (
                distance <= FAR_M or not goes_around(hull, center, robot, ring, keep, sense)
            ):
                sense, progress = 0, Progress(distance, stamp)  # the law again, from now
            elif not sense and distance > FAR_M and group_between(hull, robot, ring, keep):
                sense = around_sense(center, robot, ring)
                progress = Progress(around_distance(center, robot, ring), stamp, sense)
        if sense:
            waypoint = around_waypoint(hull, center, robot, sense, d)
            v, w = toward(robot, theta, waypoint, kv=kv, kw=kw, v_max=v_max, w_max=w_max)
            measured = around_distance(center, robot, ring)
        else:
            measured = distance
        out = safety(v, w, robots, targets, present, ghosts, target_speeds=target_speeds)
        moved = next_progress(progress, stamp, measured)
        if moved.away_from is not None and giving_way(moved, stamp):
            # Giving way or backing out of a notch (fleet.control.standoff): straight away
            # from the point, for YIELD_S from when it began.
            point = away(robot, moved.away_from)
            turned_v, turned_w = toward(robot, theta, point, kv=kv, kw=kw, v_max=v_max, w_max=w_max)
            out = safety(
                turned_v, turned_w, robots, targets, present, ghosts, target_speeds=target_speeds
            )
            turned = True
        else:
            turned = (
                out.active
                and stalled(moved, stamp, distance)
                and safety.binds(
                    out.v, out.w, robots, targets, present, ghosts, target_speeds=target_speeds
                )
            )
            if turned:  # a stand-off (fleet.control.standoff)
                others, bodies = safety.bound(
                    out.v, out.w, robots, targets, present, ghosts, target_speeds=target_speeds
                )
                start: Point | None = None
                if in_notch(bodies):  # back out of the notch between two targets
                    start = (
                        sum(targets[t][0] for t in bodies) / len(bodies),
                        sum(targets[t][1] for t in bodies) / len(bodies),
                    )
                elif not bodies and yields_to(index, others):  # give way: robots only
                    first = robots[min(others)]
                    lk = safety.params.lookahead
                    c, s_th = math.cos(theta), math.sin(theta)
                    way = (c * v - lk * s_th * w, s_th * v + lk * c * w)
                    if on_the_right(way, (first[0] - x, first[1] - y)):
                        start = (first[0], first[1])
                if start is not None:
                    moved = moved._replace(away_from=start, until=stamp + YIELD_S)
                    point = away(robot, start)
                    turned_v, turned_w = toward(
                        robot, theta, point, kv=kv, kw=kw, v_max=v_max, w_max=w_max
                    )
                else:  # the right-hand rule
                    turned_v, turned_w = turn_right(v, w, safety.params.lookahead)
                out = safety(
                    turned_v,
                    turned_w,
                    robots,
                    targets,
                    present,
                    ghosts,
                    target_speeds=target_speeds,
                )
        result = StepResult(
            out.v,
            out.w,
            velocity,
            u,
            s,
            g_i,
            desired,
            center,
            a_rot,
            terms,
            out.active,
            out.infeasible,
            out.v - law_v,
            out.w - law_w,
            out.slack,
            moved,
            turned,
            bool(sense),
        )
        return (result, next_state)

    return step


def robot_step(
    params: ControlParams,
    body_radii: Sequence[float],
    index: int,
    slots: Sequence[int] | None = None,
    share: StepShare | None = None,
) -> AgentStep:
    """The step of robot ``index`` of a team whose bodies have ``body_radii`` (m), as every
    agent runs it, from the robot's own ``params`` (:func:`fleet.config.bind.robot_params`
    binds a file's once: the ``[control]`` table with the robot's model limits and the safety
    filter); ``slots`` (None: the list order; see :func:`first_frame_slots`) and ``share`` as
    :func:`make_agent_step`'s.
    """
    return make_agent_step(
        params, len(body_radii), index, slots=slots, body_radii=body_radii, share=share
    )

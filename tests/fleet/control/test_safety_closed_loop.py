"""The safety filter in closed loop, checked on the bodies themselves.

Two robots (of either size) on random poses, each driven at the other, forwards or reversing,
or a robot and a target walking at it: the filtered commands are run through the base's
resolution and integrated exactly (:func:`fleet.control.unicycle.integrate`), and the centre
distance is compared with the sum of the body radii at every step. The oracle is geometry,
not the filter's own constraint list: every case is one where the same commands without the
filter bring the bodies into contact (checked by running them), so the filter must act.
"""

from __future__ import annotations

import math

from hypothesis import assume, event, given, settings
from hypothesis import strategies as st

from fleet.control.params import SafetyParams
from fleet.control.robots import BURGER, WAFFLE_PI, RobotModel
from fleet.control.safety import SafetyFilter
from fleet.control.unicycle import Pose, integrate

DT = 0.02  # s, 50 Hz frames
PARAMS = SafetyParams()
FAR = [(50.0, 50.0)]  # a target no filter sees
PAIR_STEPS = 150  # 3 s
TARGET_STEPS = 200  # 4 s


def _lookahead(pose: Pose) -> tuple[float, float]:
    lk = PARAMS.lookahead
    return pose.x + lk * math.cos(pose.theta), pose.y + lk * math.sin(pose.theta)


def _closing(pose: Pose, toward: tuple[float, float], speed: float) -> float:
    """``speed`` forwards if ``toward`` lies ahead of ``pose``, else reversing: at it."""
    bearing = math.atan2(toward[1] - pose.y, toward[0] - pose.x)
    return speed if math.cos(bearing - pose.theta) >= 0.0 else -speed


def _pair_gap(
    models: tuple[RobotModel, RobotModel],
    poses: tuple[Pose, Pose],
    commands: tuple[tuple[float, float], tuple[float, float]],
    filtered: bool,
) -> tuple[float, int]:
    """The smallest centre distance of the two robots over the run, and the number of steps
    on which a filter changed a command."""
    radii = [m.body_radius for m in models]
    filters = [SafetyFilter(PARAMS, radii, i, m.v_max, m.w_max) for i, m in enumerate(models)]
    a, b = poses
    gap, active = math.dist(a[:2], b[:2]), 0
    for _ in range(PAIR_STEPS):
        rows = [tuple(a), tuple(b)]
        out = []
        for f, (v, w) in zip(filters, commands, strict=True):
            if filtered:
                got = f(v, w, rows, FAR)
                active += got.active
                v, w = got.v, got.w
            out.append((v, w))
        a = integrate(a, *models[0].executed(*out[0]), DT)
        b = integrate(b, *models[1].executed(*out[1]), DT)
        gap = min(gap, math.dist(a[:2], b[:2]))
    return gap, active


model = st.sampled_from([WAFFLE_PI, BURGER])
angle = st.floats(min_value=-math.pi, max_value=math.pi)
deviation = st.floats(min_value=-0.5, max_value=0.5)  # rad, off the line between the two
fraction = st.floats(min_value=0.5, max_value=1.0)  # of v_max
turn = st.floats(min_value=-0.3, max_value=0.3)  # of w_max


@settings(max_examples=150, deadline=None)
@given(
    models=st.tuples(model, model),
    bearing=angle,
    gap=st.floats(min_value=0.0, max_value=0.4),  # m, between the look-ahead contact and here
    faces=st.tuples(st.booleans(), st.booleans()),  # facing the other robot, or backing to it
    deviations=st.tuples(deviation, deviation),
    speeds=st.tuples(fraction, fraction),
    turns=st.tuples(turn, turn),
    b_drives=st.booleans(),
)
def test_a_pair_driven_together_in_closed_loop_never_touches_bodies(
    models: tuple[RobotModel, RobotModel],
    bearing: float,
    gap: float,
    faces: tuple[bool, bool],
    deviations: tuple[float, float],
    speeds: tuple[float, float],
    turns: tuple[float, float],
    b_drives: bool,
) -> None:
    # Robot a at the origin, robot b along ``bearing``; each faces the other or turns its back
    # to it (then it closes in by reversing), up to 0.5 rad off the line between them.
    contact = models[0].body_radius + models[1].body_radius
    distance = contact + PARAMS.margin + 4 * PARAMS.lookahead + gap
    th_a = bearing + (0.0 if faces[0] else math.pi) + deviations[0]
    th_b = bearing + (math.pi if faces[1] else 0.0) + deviations[1]
    a = Pose(0.0, 0.0, th_a)
    b = Pose(distance * math.cos(bearing), distance * math.sin(bearing), th_b)
    # The start is one the filter can keep: the look-ahead points (each within 0.05 m of its
    # centre) at least the pair's contact distance (bodies, margin, both allowances) apart.
    start = math.dist(_lookahead(a), _lookahead(b))
    assert start >= contact + PARAMS.margin + 2 * PARAMS.lookahead - 1e-9
    commands = (
        (_closing(a, b[:2], speeds[0] * models[0].v_max), turns[0] * models[0].w_max),
        (
            (_closing(b, a[:2], speeds[1] * models[1].v_max), turns[1] * models[1].w_max)
            if b_drives
            else (0.0, 0.0)
        ),
    )
    # Without the filter these commands bring the bodies into contact.
    unfiltered, _ = _pair_gap(models, (a, b), commands, filtered=False)
    assume(unfiltered < contact)
    event("reversing" if not faces[0] or (b_drives and not faces[1]) else "forwards only")
    nearest, active = _pair_gap(models, (a, b), commands, filtered=True)
    assert active > 0  # the filter acted (it had to)
    assert nearest >= contact, f"bodies overlap by {contact - nearest:.4f} m"


def test_two_robots_reversing_back_to_back_keep_the_pair_lookahead_allowance() -> None:
    # Back to back, each robot's look-ahead point is 0.05 m on the far side of its centre, so
    # the centres are 0.1 m nearer than the look-ahead points: without the pair's two
    # look-ahead allowances in its contact distance the filter lets them overlap (0.39 m
    # between centres against a 0.44 m contact distance).
    poses = (Pose(-0.6, 0.0, math.pi), Pose(0.6, 0.0, 0.0))
    reverse = (-WAFFLE_PI.v_max, 0.0)
    unfiltered, _ = _pair_gap((WAFFLE_PI, WAFFLE_PI), poses, (reverse, reverse), filtered=False)
    assert unfiltered < 2 * WAFFLE_PI.body_radius  # the positive control: they would collide
    nearest, _ = _pair_gap((WAFFLE_PI, WAFFLE_PI), poses, (reverse, reverse), filtered=True)
    assert nearest >= 2 * WAFFLE_PI.body_radius + PARAMS.margin / 2


@settings(max_examples=150, deadline=None)
@given(
    robot=model,
    bearing=angle,
    gap=st.floats(min_value=0.0, max_value=0.4),
    faces=st.booleans(),
    deviation=deviation,
    speed=st.one_of(st.just(0.0), fraction),
    turn=turn,
    target_radius=st.one_of(st.none(), st.floats(min_value=0.1, max_value=0.3)),
    walk=st.tuples(st.floats(min_value=0.05, max_value=0.2), deviation),
)
def test_a_robot_driven_at_a_walking_target_never_touches_its_body(
    robot: RobotModel,
    bearing: float,
    gap: float,
    faces: bool,
    deviation: float,
    speed: float,
    turn: float,
    target_radius: float | None,
    walk: tuple[float, float],
) -> None:
    # The robot at the origin, the target along ``bearing`` walking at it at up to 0.2 m/s
    # (slower than the robot, faster than the target test's walkers), 0.5 rad off the line at
    # most; the robot is driven at it, forwards or reversing, or stands.
    radius = PARAMS.target_radius if target_radius is None else target_radius
    contact = robot.body_radius + radius
    distance = contact + PARAMS.margin + PARAMS.lookahead + 0.05 + gap
    start = Pose(0.0, 0.0, bearing + (0.0 if faces else math.pi) + deviation)
    q0 = (distance * math.cos(bearing), distance * math.sin(bearing))
    vt, off = walk
    heading = bearing + math.pi + off
    velocity = (vt * math.cos(heading), vt * math.sin(heading))

    def target(k: int) -> tuple[float, ...]:
        x, y = q0[0] + velocity[0] * DT * k, q0[1] + velocity[1] * DT * k
        return (x, y) if target_radius is None else (x, y, target_radius)

    command = (_closing(start, q0, speed * robot.v_max), turn * robot.w_max)
    f = SafetyFilter(PARAMS, [robot.body_radius], 0, robot.v_max, robot.w_max)

    def run(filtered: bool) -> tuple[float, int]:
        pose, nearest, active = start, math.inf, 0
        for k in range(TARGET_STEPS):
            nearest = min(nearest, math.dist(pose[:2], target(k)[:2]))
            v, w = command
            if filtered:
                out = f(v, w, [tuple(pose)], [target(k)])
                active += out.active
                v, w = out.v, out.w
            pose = integrate(pose, *robot.executed(v, w), DT)
        return nearest, active

    unfiltered, _ = run(filtered=False)
    assume(unfiltered < contact)  # without the filter, contact
    nearest, active = run(filtered=True)
    assert active > 0
    assert nearest >= contact, f"bodies overlap by {contact - nearest:.4f} m"

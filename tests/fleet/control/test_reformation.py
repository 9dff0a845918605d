"""The step with an active set (issue 12, re-formation): the k-robot reference in slot order,
the same formation in every agent, today's step bit for bit with every robot active, and the
goal jump of a change bounded by the formation's geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import fleet.control.agent as agent_module
from fleet.control.agent import AgentStep, StepResult, make_agent_step
from fleet.control.formation import Aligner, active_reference, reference_positions
from fleet.control.params import ControlParams, Method, SafetyParams
from fleet.control.pid import PidState
from fleet.control.types import FloatArray

TWO_PI = 2.0 * math.pi
D = 1.5  # m


def jump_bound(n: int, d_ic: float) -> float:
    """The goal jump when one robot of n in formation leaves or comes back, all at d_ic from
    q_c: each goal turns about q_c by at most pi (k - 1) / (n k), k = n - 1."""
    k = n - 1
    return 2.0 * d_ic * math.sin(math.pi * (k - 1) / (2.0 * n * k))


def ring(n: int, radius: float, phase: float) -> list[list[float]]:
    """n robots evenly on a circle about the origin, in counter-clockwise list order."""
    return [
        [
            radius * math.cos(phase + TWO_PI * (i + 1) / n),
            radius * math.sin(phase + TWO_PI * (i + 1) / n),
            0.0,
        ]
        for i in range(n)
    ]


def steps_of(params: ControlParams, n: int, slots: list[int] | None = None) -> list[AgentStep]:
    return [make_agent_step(params, n, i, slots=slots) for i in range(n)]


def goal(
    step: AgentStep,
    robots: list[list[float]],
    targets: list[list[float]],
    active: tuple[bool, ...] | None,
) -> tuple[float, float]:
    return step(PidState(), 0.0, robots, targets, None, active)[0].desired


@st.composite
def frames(draw: st.DrawFn) -> tuple[int, list[list[float]], list[list[float]]]:
    """n robots (x, y, heading) and 1-4 targets, spread so the frame is not degenerate."""
    n = draw(st.integers(min_value=3, max_value=9))
    coord = st.floats(min_value=-6.0, max_value=6.0)
    robots = [[draw(coord), draw(coord), draw(st.floats(-math.pi, math.pi))] for _ in range(n)]
    targets = [
        [draw(st.floats(-1.0, 1.0)), draw(st.floats(-1.0, 1.0))]
        for _ in range(draw(st.integers(1, 4)))
    ]
    return n, robots, targets


# ---------------------------------------------------------------------------------------------
# Every robot active: today's step.


@settings(max_examples=60, deadline=None)
@given(st.data(), frames(), st.sampled_from(["hull", "clearance", "center"]), st.booleans())
def test_every_robot_active_is_the_step_without_a_mask_bit_for_bit(
    data: st.DataObject,
    frame: tuple[int, list[list[float]], list[list[float]]],
    method: Method,
    with_present: bool,
) -> None:
    n, robots, targets = frame
    slots = data.draw(st.permutations(range(n)))
    filtered = data.draw(st.booleans())
    present = tuple(k != n - 1 for k in range(n)) if with_present else None
    params = ControlParams(d=D, method=method, safety=SafetyParams() if filtered else None)
    for i in range(n - 1 if with_present else n):
        step = make_agent_step(params, n, i, slots=slots)
        state = PidState(stamp=-0.02, error=(0.1, -0.2), integral=(0.01, 0.0))
        plain = step(state, 0.0, robots, targets, present)
        masked = step(state, 0.0, robots, targets, present, (True,) * n)
        listed = step(state, 0.0, robots, targets, present, [True] * n)
        assert plain == masked == listed


def test_the_k_reference_of_every_robot_is_the_reference_the_step_uses() -> None:
    slots = [3, 0, 4, 1, 2]
    ref = reference_positions(5, 1.3)[slots]
    assert np.array_equal(active_reference((True,) * 5, 1.3, slots), ref)
    assert np.array_equal(active_reference((True,) * 5, 1.3), reference_positions(5, 1.3))


# ---------------------------------------------------------------------------------------------
# The active set's formation.


@st.composite
def masks(draw: st.DrawFn, n: int, at_least: int) -> tuple[bool, ...]:
    chosen = draw(st.sets(st.integers(0, n - 1), min_size=at_least, max_size=n))
    return tuple(k in chosen for k in range(n))


@settings(max_examples=60, deadline=None)
@given(st.data(), frames(), st.sampled_from(["hull", "clearance", "center"]))
def test_every_agent_builds_the_same_k_formation_from_the_same_frame(
    data: st.DataObject, frame: tuple[int, list[list[float]], list[list[float]]], method: Method
) -> None:
    """Every active agent finds the same a_rot, and their goal directions about q_c are the
    k-robot circle rotated by it: 2 pi / k apart, counter-clockwise in slot order."""
    n, robots, targets = frame
    slots = data.draw(st.permutations(range(n)))
    active = data.draw(masks(n, 2))
    params = ControlParams(d=D, method=method)
    members = [j for j in range(n) if active[j]]
    results: dict[int, StepResult] = {
        j: make_agent_step(params, n, j, slots=slots)(
            PidState(), 0.0, robots, targets, None, active
        )[0]
        for j in members
    }
    a_rots = {r.a_rot for r in results.values()}
    assert len(a_rots) == 1
    k = len(members)
    ranked = sorted(members, key=lambda j: slots[j])
    a_rot = a_rots.pop()
    for rank, j in enumerate(ranked):
        r = results[j]
        # goal - q_c = s R (q*_i - q*_c); q*_i is at angle 2 pi (rank + 1) / k.
        gx, gy = r.desired[0] - r.center[0], r.desired[1] - r.center[1]
        want = a_rot + TWO_PI * (rank + 1) / k
        assert abs(math.remainder(math.atan2(gy, gx) - want, TWO_PI)) < 1e-7


@settings(max_examples=100, deadline=None)
@given(
    st.integers(min_value=2, max_value=10),
    st.integers(min_value=1, max_value=9),
    st.lists(st.floats(-5.0, 5.0), min_size=20, max_size=20),
)
def test_a_cyclic_shift_of_the_ranks_gives_the_same_goals(
    k: int, shift: int, xs: list[float]
) -> None:
    """Why slot order is the assignment: any other cyclic shift of the k-reference rotates it by
    a multiple of 2 pi / k, which the Kabsch rotation undoes; every R q*_i is the same."""
    positions = np.array(xs[: 2 * k]).reshape(k, 2)
    centered = positions - positions.mean(axis=0)
    ref = reference_positions(k, 1.0)
    z = np.sum((ref[:, 0] - 1j * ref[:, 1]) * (centered[:, 0] + 1j * centered[:, 1]))
    assume(abs(z) > 1e-3)  # a well-defined rotation (p and p_perp not both ~0)
    shifted = np.roll(ref, shift % k, axis=0)

    def rotated(reference: FloatArray) -> FloatArray:
        a = Aligner(reference).angle(positions.tolist())
        c, s = math.cos(a), math.sin(a)
        out: FloatArray = reference @ np.array([[c, -s], [s, c]]).T
        return out

    assert np.allclose(rotated(ref), rotated(shifted), atol=1e-9)


def test_the_inactive_robots_do_not_move_the_active_ones_goals() -> None:
    params = ControlParams(d=D, method="hull")
    robots = ring(6, 2.0, 0.3)
    active = (True, True, False, True, True, True)
    steps = steps_of(params, 6)
    before = [goal(steps[j], robots, [[0.0, 0.0]], active) for j in range(6) if active[j]]
    robots[2] = [5.0, -7.0, 1.0]  # the stopped robot anywhere
    after = [goal(steps[j], robots, [[0.0, 0.0]], active) for j in range(6) if active[j]]
    assert before == after


def test_kabsch_takes_the_active_robots_that_are_present() -> None:
    params = ControlParams(d=D, method="hull")
    robots = ring(6, 2.0, 0.3)
    robots[4][0] += 0.4  # off the circle: the absent robot would move the rotation
    active = (True, True, False, True, True, True)
    present = (True, True, True, True, False, True)
    result = make_agent_step(params, 6, 0)(PidState(), 0.0, robots, [[0.0, 0.0]], present, active)[
        0
    ]
    members = [0, 1, 3, 4, 5]
    want = Aligner(active_reference(active, params.d0)).angle_of_subset(
        [robots[j] for j in members], [present[j] for j in members]
    )
    assert result.a_rot == want
    all_present = make_agent_step(params, 6, 0)(PidState(), 0.0, robots, [[0.0, 0.0]], None, active)
    assert all_present[0].a_rot != want


def test_two_active_robots_hold_opposite_points() -> None:
    params = ControlParams(d=D, method="hull")
    robots = [[D, 0.0, 0.0], [3.0, 4.0, 0.0], [-D, 0.0, math.pi]]
    active = (True, False, True)
    for j in (0, 2):
        result = make_agent_step(params, 3, j)(PidState(), 0.0, robots, [[0.0, 0.0]], None, active)[
            0
        ]
        assert result.u == pytest.approx((0.0, 0.0), abs=1e-12)


@pytest.mark.parametrize("method", ["hull", "clearance", "center"])
def test_a_lone_active_robot_keeps_its_distance_on_its_own_ray(method: Method) -> None:
    params = ControlParams(d=D, method=method, center_radius=2.5)
    robots = [[3.0, 4.0, 0.0], [1.0, 1.0, 0.0], [-2.0, 0.0, 0.0]]
    active = (True, False, False)
    result = make_agent_step(params, 3, 0)(PidState(), 0.0, robots, [[0.0, 0.0]], None, active)[0]
    radius = 2.5 if method == "center" else D
    assert result.desired == pytest.approx((0.6 * radius, 0.8 * radius), abs=1e-12)
    on_center = make_agent_step(params, 3, 0)(
        PidState(), 0.0, [[0.0, 0.0, 0.0], *robots[1:]], [[0.0, 0.0]], None, active
    )[0]
    assert all(math.isfinite(x) for x in (on_center.v, on_center.w, *on_center.desired))


# ---------------------------------------------------------------------------------------------
# The goal jump when the set changes.


@settings(max_examples=40, deadline=None)
@given(
    st.integers(min_value=3, max_value=10),
    st.floats(-math.pi, math.pi),
    st.floats(0.5, 3.0),
    st.data(),
)
def test_one_robot_leaving_a_formation_moves_each_goal_at_most_the_bound(
    n: int, phase: float, d: float, data: st.DataObject
) -> None:
    """n robots in formation at d from one target: when robot j leaves, each other goal turns
    about q_c by at most pi (k - 1) / (n k); the bound is reached (the two goals beside the gap
    turn by it)."""
    j = data.draw(st.integers(0, n - 1))
    params = ControlParams(d=d, method="hull")
    steps, robots, targets = steps_of(params, n), ring(n, d, phase), [[0.0, 0.0]]
    active = tuple(i != j for i in range(n))
    jumps = [
        math.dist(goal(steps[i], robots, targets, None), goal(steps[i], robots, targets, active))
        for i in range(n)
        if i != j
    ]
    assert max(jumps) == pytest.approx(jump_bound(n, d), rel=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.integers(min_value=3, max_value=10), st.floats(-math.pi, math.pi), st.data())
def test_one_robot_coming_back_moves_each_goal_at_most_the_bound(
    n: int, phase: float, data: st.DataObject
) -> None:
    """The k = n - 1 in their formation, robot j back in the middle of the gap it left."""
    j = data.draw(st.integers(0, n - 1))
    k = n - 1
    members = [i for i in range(n) if i != j]
    robots: list[list[float]] = [[0.0, 0.0, 0.0]] * n
    for rank, i in enumerate(members):
        a = phase + TWO_PI * (rank + 1) / k
        robots[i] = [D * math.cos(a), D * math.sin(a), 0.0]
    gap = phase + TWO_PI * (j + 0.5) / k  # between ranks j - 1 and j (cyclically)
    robots[j] = [D * math.cos(gap), D * math.sin(gap), 0.0]
    steps, targets = steps_of(ControlParams(d=D, method="hull"), n), [[0.0, 0.0]]
    active = tuple(i != j for i in range(n))
    jumps = [
        math.dist(goal(steps[i], robots, targets, active), goal(steps[i], robots, targets, None))
        for i in members
    ]
    assert max(jumps) <= jump_bound(n, D) * (1 + 1e-9)
    assert max(jumps) == pytest.approx(jump_bound(n, D), rel=1e-6)


# ---------------------------------------------------------------------------------------------
# The safety filter, the cache and the checks.


def test_an_inactive_robot_stays_in_the_safety_filter() -> None:
    """A stopped robot right ahead: the filter brakes for it, though it is not in the
    formation; the same frame without its body (absent) does not."""
    params = ControlParams(d=D, method="hull", safety=SafetyParams())
    robots = [[2.0, 0.0, math.pi / 2], [2.0, 0.5, 0.0], [-2.0, 0.0, 0.0], [0.0, -2.0, 0.0]]
    step = make_agent_step(params, 4, 0)
    state = PidState()
    targets = [[0.0, 0.0]]
    far = [[2.0, 0.0, math.pi / 2], [2.0, 50.0, 0.0], [-2.0, 0.0, 0.0], [0.0, -2.0, 0.0]]
    active = (True, False, True, True)
    law = step(state, 0.0, far, targets, None, active)[0]
    assert law.v > 0.0  # the law drives robot 0 toward +y, where robot 1 stands
    near = step(state, 0.0, robots, targets, None, active)[0]
    assert near.safety_active
    assert near.v < law.v
    absent = step(state, 0.0, robots, targets, (True, False, True, True), active)[0]
    assert not absent.safety_active


def test_the_formation_of_an_active_set_is_built_once(monkeypatch: pytest.MonkeyPatch) -> None:
    built: list[tuple[bool, ...]] = []
    real = agent_module.active_formation

    def counting(
        params: ControlParams, active: tuple[bool, ...], index: int, slots: list[int] | None
    ) -> agent_module.Formation:
        built.append(tuple(active))
        return real(params, active, index, slots)

    monkeypatch.setattr(agent_module, "active_formation", counting)
    step = make_agent_step(ControlParams(d=D, method="hull"), 5, 0)
    robots, targets = ring(5, 2.0, 0.1), [[0.0, 0.0]]
    one, other = (True, True, False, True, True), (True, False, True, True, True)
    for _ in range(10):
        step(PidState(), 0.0, robots, targets, None, one)
    step(PidState(), 0.0, robots, targets, None, list(one))
    step(PidState(), 0.0, robots, targets, None, other)
    step(PidState(), 0.0, robots, targets, None, one)
    assert built == [one, other]


def test_the_cache_of_active_sets_is_bounded(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(agent_module, "CACHED_FORMATIONS", 2)
    built: list[tuple[bool, ...]] = []
    real = agent_module.active_formation

    def counting(
        params: ControlParams, active: tuple[bool, ...], index: int, slots: list[int] | None
    ) -> agent_module.Formation:
        built.append(tuple(active))
        return real(params, active, index, slots)

    monkeypatch.setattr(agent_module, "active_formation", counting)
    step = make_agent_step(ControlParams(d=D, method="hull"), 5, 0)
    robots, targets = ring(5, 2.0, 0.1), [[0.0, 0.0]]
    sets = [tuple(k != j for k in range(5)) for j in (1, 2, 3)]
    for active in (*sets, sets[0]):
        step(PidState(), 0.0, robots, targets, None, active)
    assert built == [*sets, sets[0]]  # the first was dropped when the third came


def test_the_step_of_an_inactive_robot_is_refused() -> None:
    step = make_agent_step(ControlParams(d=D, method="hull"), 4, 2)
    with pytest.raises(ValueError, match="robot 2 is not active"):
        step(PidState(), 0.0, ring(4, 2.0, 0.0), [[0.0, 0.0]], None, (True, True, False, True))


def test_an_active_mask_of_the_wrong_length_is_refused() -> None:
    step = make_agent_step(ControlParams(d=D, method="hull"), 4, 0)
    with pytest.raises(ValueError, match=r"active must have shape \(4,\), got 3"):
        step(PidState(), 0.0, ring(4, 2.0, 0.0), [[0.0, 0.0]], None, (True, True, False))

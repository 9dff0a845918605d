"""The agents of a host share a frame's hull, q_c and Kabsch angle (fleet.control.shared):
every agent's step is the same, bit for bit, as computed alone, and the shared pieces are
computed once a frame for the whole host."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from fleet.control.agent import StepResult, make_agent_step
from fleet.control.formation import Aligner, reference_positions
from fleet.control.params import ControlParams, Method, SafetyParams
from fleet.control.pid import PidState
from fleet.control.shared import StepShare
from tests.fleet.control.test_reformation import frames as reformation_frames


@st.composite
def frames(
    draw: st.DrawFn,
) -> tuple[list[list[float]], list[list[float]], tuple[bool, ...] | None]:
    """A frame of the re-formation tests and which robots it has (None: all)."""
    n, robots, targets = draw(reformation_frames())
    present = draw(st.none() | st.lists(st.booleans(), min_size=n, max_size=n).map(tuple))
    return robots, targets, present


@settings(max_examples=150, deadline=None)
@given(
    st.lists(frames(), min_size=1, max_size=4),
    st.sampled_from(["hull", "clearance", "center"]),
    st.booleans(),
)
def test_shared_steps_are_the_steps_alone_bit_for_bit(
    run: list[tuple[list[list[float]], list[list[float]], tuple[bool, ...] | None]],
    method: Method,
    safety: bool,
) -> None:
    n = len(run[0][0])
    run = [f for f in run if len(f[0]) == n]  # one team size through the run
    params = ControlParams(d=1.5, method=method, safety=SafetyParams() if safety else None)
    share = StepShare()
    alone = [make_agent_step(params, n, i) for i in range(n)]
    hosted = [make_agent_step(params, n, i, share=share) for i in range(n)]
    states_alone = [PidState()] * n
    states_hosted = [PidState()] * n
    for k, (robots, targets, present) in enumerate(run):
        stamp = 0.02 * k
        for i in range(n):
            if present is not None and not present[i]:
                continue  # an agent whose own robot is absent does not step
            a, states_alone[i] = alone[i](states_alone[i], stamp, robots, targets, present)
            b, states_hosted[i] = hosted[i](states_hosted[i], stamp, robots, targets, present)
            assert _bits(b) == _bits(a), (k, i)
            assert states_hosted[i] == states_alone[i]


def _bits(result: StepResult) -> str:
    """Every number of a step, exactly (repr of a float is its bits; NaN equals NaN here)."""
    return repr(result)


def test_a_host_computes_the_hull_and_angle_once_a_frame() -> None:
    n = 5
    params = ControlParams(d=1.5, method="hull")
    share = StepShare()
    steps = [make_agent_step(params, n, i, share=share) for i in range(n)]
    targets = [[0.0, 0.0], [1.0, 0.2], [0.4, 0.9]]
    for k in range(3):
        robots = [
            [3.0 * math.cos(a), 3.0 * math.sin(a) + 0.1 * k, 0.0]
            for a in (2 * math.pi * j / n for j in range(n))
        ]
        rows = [list(t) for t in targets]  # each frame's own lists, as SharedRead makes them
        for i, step in enumerate(steps):
            step(PidState(), 0.0, robots, rows, None)
            assert share.computed == 2 * k + 2, (k, i)  # the first agent's hull and angle
    # New lists with the same numbers are new rows: computed afresh, never taken as the old.
    steps[0](PidState(), 0.0, [list(r) for r in robots], [list(t) for t in targets], None)
    assert share.computed == 8


def test_the_same_rows_with_another_present_mask_are_aligned_afresh() -> None:
    aligner = Aligner(reference_positions(4, 1.0))
    robots = [[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [-2.0, 0.3, 0.0], [0.5, -2.0, 0.0]]
    share = StepShare()
    mask = (True, True, False, True)
    assert share.angle(aligner, robots, None) == aligner.angle(robots)
    assert share.angle(aligner, robots, mask) == aligner.angle_of_subset(robots, mask)
    assert aligner.angle(robots) != aligner.angle_of_subset(robots, mask)


def test_aligners_of_one_reference_share_a_key_and_others_do_not() -> None:
    a = Aligner(reference_positions(5, 1.0))
    b = Aligner(reference_positions(5, 1.0))
    c = Aligner(reference_positions(5, 1.0)[[1, 0, 2, 3, 4]])
    assert a.key == b.key
    assert a.key != c.key

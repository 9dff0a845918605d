"""The controller: fleet.control.agent's step's numbers, zero commands and why, PID restarts,
the formation slots of order = angular and the safety filter's numbers."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any, ClassVar

import msgspec
import numpy as np
import pytest
from numpy.typing import NDArray

from fleet.config.bind import team_step
from fleet.config.digest import team_hash
from fleet.config.loader import load_team
from fleet.control.agent import AgentStep, StepResult, first_frame_slots, step_numbers
from fleet.control.formation import Mask, Rows
from fleet.control.occlusion import Ghost, occluded_body
from fleet.control.pid import PidState, PidTerms
from fleet.control.standoff import Progress
from fleet.wire.messages import Command, Frame, Telemetry, encode
from robot_agent.controller import Controller, Output
from tests.robot_agent.helpers import (
    LAB_ROOM,
    LAB_ROOM_HULL,
    Run,
    make_frame,
    robot_rows,
    target_rows,
)

LATE = 400  # a frame of the run where the robots are near the formation: commands not saturated
WALL = 1.7e9  # s, the fake wall clock


def controller(run: Run, robot: str = "r1", step: AgentStep | None = None) -> Controller:
    ticks = itertools.count(0.0, 1e-5)  # each reading of the timer 10 us after the last
    return Controller(
        run.team, robot, start=0.0, step=step, wall=lambda: WALL, timer=lambda: float(next(ticks))
    )


def agent_step(run: Run, robot: str = "r1", slots: tuple[int, ...] | None = None) -> AgentStep:
    """The step an agent of ``run``'s team builds (paper-test1: order = listed, slots None)."""
    return team_step(run.team, run.team.ids.index(robot), slots)


def step_on(
    run: Run,
    step: AgentStep,
    state: PidState,
    k: int,
    present: NDArray[np.bool_] | tuple[bool, ...] | None = None,
) -> tuple[StepResult, PidState]:
    mask = None if present is None else tuple(bool(p) for p in present)
    return step(state, float(run.times[k]), robot_rows(run, k), target_rows(run, k), mask)


def assert_same(out: Output, result: StepResult, frame: Frame) -> None:
    cmd, tel = out
    assert (cmd.v, cmd.w) == (result.v, result.w)
    assert (cmd.frame_seq, cmd.stamp) == (frame.seq, frame.stamp)
    assert tel.status == "ok"
    assert (tel.v, tel.w, tel.s, tel.a_rot) == (result.v, result.w, result.s, result.a_rot)
    assert (tel.u, tel.g, tel.desired, tel.center) == (
        result.u,
        result.g,
        result.desired,
        result.center,
    )
    assert (tel.pid_p, tel.pid_i, tel.pid_d) == result.pid
    assert (tel.safety_active, tel.safety_infeasible, tel.safety_dv, tel.safety_dw) == (
        result.safety_active,
        result.safety_infeasible,
        result.safety_dv,
        result.safety_dw,
    )


def assert_zero(out: Output, status: str, frame_seq: int) -> None:
    cmd, tel = out
    assert (cmd.v, cmd.w, cmd.frame_seq) == (0.0, 0.0, frame_seq)
    assert (tel.status, tel.frame_seq, tel.v, tel.w) == (status, frame_seq, 0.0, 0.0)
    assert tel.seq == cmd.seq
    assert tel.reason


@pytest.mark.parametrize("robot", ["r1", "r4"])
def test_commands_equal_the_agent_step_frame_after_frame(run: Run, robot: str) -> None:
    ctl, step, state = controller(run, robot), agent_step(run, robot), PidState()
    for k in range(LATE, LATE + 10):
        frame = make_frame(run, k)
        assert ctl.accepts(frame)
        out = ctl.on_frame(frame, now=0.0)
        result, state = step_on(run, step, state, k)
        assert_same(out, result, frame)
        assert abs(result.v) < run.team.control.v_max  # not saturated: the numbers say something
    assert ctl.pid == state
    assert state.integral != (0.0, 0.0)


def test_each_robot_gets_its_own_command(run: Run) -> None:
    frame = make_frame(run, LATE)
    commands = {controller(run, r).on_frame(frame, 0.0).command.v for r in run.team.ids}
    assert len(commands) == 5


def test_absent_robots_reach_the_step_as_the_present_mask(run: Run) -> None:
    frame = make_frame(run, LATE, absent={"r3"})
    present = np.array([True, True, False, True, True])
    result, _ = step_on(run, agent_step(run), PidState(), LATE, present)
    full, _ = step_on(run, agent_step(run), PidState(), LATE)
    assert_same(controller(run).on_frame(frame, 0.0), result, frame)
    assert result.a_rot != full.a_rot


def test_frames_not_newer_than_the_last_handled_are_refused(run: Run) -> None:
    ctl = controller(run)
    assert ctl.accepts(make_frame(run, 5, seq=5))
    ctl.on_frame(make_frame(run, 5, seq=5), 0.0)
    assert not ctl.accepts(make_frame(run, 5, seq=5))
    assert not ctl.accepts(make_frame(run, 4, seq=4))
    assert ctl.accepts(make_frame(run, 6, seq=6))


def test_inputs_are_stale_after_three_frame_periods_of_wall_time(run: Run) -> None:
    ctl = Controller(run.team, "r1", speed=2.0, start=100.0)  # 50 Hz at 2x: 10 ms periods
    assert ctl.stale_after == pytest.approx(0.03)
    assert not ctl.is_stale(100.029)
    assert ctl.is_stale(100.031)
    ctl.on_frame(make_frame(run, 0), now=200.0)
    assert not ctl.is_stale(200.029)
    assert ctl.is_stale(200.031)


def test_stale_inputs_give_a_zero_command_without_a_frame(run: Run) -> None:
    ctl = controller(run)
    first = ctl.on_stale(now=1.0)
    assert_zero(first, "stale", -1)
    assert "no frame yet" in first.telemetry.reason
    frame = make_frame(run, LATE)
    ctl.on_frame(frame, now=2.0)
    later = ctl.on_stale(now=2.5)
    assert_zero(later, "stale", -1)
    assert later.command.stamp == frame.stamp
    assert later.command.sent == WALL
    assert f"since frame {frame.seq}" in later.telemetry.reason


def test_stale_periods_count_each_gap_once(run: Run) -> None:
    ctl = controller(run)
    ctl.on_stale(1.0)
    ctl.on_stale(1.02)
    assert ctl.stale_periods == 1
    ctl.on_frame(make_frame(run, 1), 2.0)
    ctl.on_stale(3.0)
    assert ctl.stale_periods == 2


def test_resuming_after_lost_frames_restarts_the_pid(run: Run) -> None:
    ctl, step, state = controller(run), agent_step(run), PidState()
    for k in range(LATE, LATE + 5):
        ctl.on_frame(make_frame(run, k), 0.0)
        _, state = step_on(run, step, state, k)
    ctl.on_stale(1.0)
    frame = make_frame(run, LATE + 10)  # frames LATE + 5 .. LATE + 9 never came
    out = ctl.on_frame(frame, 2.0)
    fresh, _ = step_on(run, step, PidState(), LATE + 10)
    carried, _ = step_on(run, step, state, LATE + 10)
    assert_same(out, fresh, frame)
    assert (carried.v, carried.w) != (fresh.v, fresh.w)


def test_resuming_after_lost_frames_restarts_the_pid_without_a_stale_tick(run: Run) -> None:
    """A process stopped (SIGSTOP) and resumed: no stale tick ran while frames were lost, but
    the next frame comes after the stale window of wall time and a gap in frame time."""
    ctl, step, state = controller(run), agent_step(run), PidState()
    for k in range(LATE, LATE + 5):
        ctl.on_frame(make_frame(run, k), 0.02 * k)
        _, state = step_on(run, step, state, k)
    frame = make_frame(run, LATE + 30)  # 0.5 s of frames lost: under STAMP_JUMP
    out = ctl.on_frame(frame, 0.02 * (LATE + 30))
    fresh, _ = step_on(run, step, PidState(), LATE + 30)
    carried, _ = step_on(run, step, state, LATE + 30)
    assert_same(out, fresh, frame)
    assert (carried.v, carried.w) != (fresh.v, fresh.w)


def test_a_stream_only_late_by_the_wall_clock_keeps_the_pid(run: Run) -> None:
    ctl, step, state = controller(run), agent_step(run), PidState()
    for k in range(LATE, LATE + 5):
        ctl.on_frame(make_frame(run, k), 0.0)
        _, state = step_on(run, step, state, k)
    assert ctl.on_stale(1.0).telemetry.status == "stale"  # the robot is stopped meanwhile
    frame = make_frame(run, LATE + 5)  # the next frame after all: nothing was lost
    carried, _ = step_on(run, step, state, LATE + 5)
    assert_same(ctl.on_frame(frame, 2.0), carried, frame)


@pytest.mark.parametrize("jump", [10.0, -10.0, 1.5, -0.05])
def test_stamps_that_jump_on_a_live_stream_restart_the_pid(run: Run, jump: float) -> None:
    """The source's clock jumped, no frame was late: carried, the PID would integrate the
    jump at once (+10 s) or freeze until the stamps pass the old ones (back)."""
    ctl, step, state = controller(run), agent_step(run), PidState()
    for k in range(LATE, LATE + 5):
        ctl.on_frame(make_frame(run, k), 0.02 * k)
        _, state = step_on(run, step, state, k)
    assert not ctl.is_stale(0.02 * (LATE + 5))
    frame = msgspec.structs.replace(make_frame(run, LATE + 5), stamp=run.times[LATE + 5] + jump)
    rows = robot_rows(run, LATE + 5), target_rows(run, LATE + 5)
    fresh, _ = step(PidState(), frame.stamp, *rows)
    carried, _ = step(state, frame.stamp, *rows)
    assert_same(ctl.on_frame(frame, 0.02 * (LATE + 5)), fresh, frame)
    assert fresh.pid.i == fresh.pid.d == (0.0, 0.0)
    assert (carried.v, carried.w) != (fresh.v, fresh.w)


def test_skipped_frames_within_the_jump_bound_keep_the_pid_of_a_live_stream(run: Run) -> None:
    ctl, step, state = controller(run), agent_step(run), PidState()
    for k in range(LATE, LATE + 5):
        ctl.on_frame(make_frame(run, k), 0.0)
        _, state = step_on(run, step, state, k)
    frame = make_frame(run, LATE + 45)  # 0.8 s of frame time on, < STAMP_JUMP
    carried, _ = step_on(run, step, state, LATE + 45)
    assert_same(ctl.on_frame(frame, 0.0), carried, frame)


@pytest.mark.parametrize(
    ("status", "absent", "invalid"),
    [
        ("missing", {"r1"}, set()),
        ("invalid", set(), {"r1"}),
        ("no_targets", {"t1", "t2"}, {"t3", "t4"}),
    ],
)
def test_an_unusable_frame_gives_zero_with_its_seq_then_a_fresh_pid(
    run: Run, status: str, absent: set[str], invalid: set[str]
) -> None:
    ctl, step = controller(run), agent_step(run)
    for k in range(LATE, LATE + 5):
        ctl.on_frame(make_frame(run, k), 0.0)
    out = ctl.on_frame(make_frame(run, LATE + 5, absent=absent, invalid=invalid), 0.0)
    assert_zero(out, status, LATE + 5)
    frame = make_frame(run, LATE + 6)
    fresh, _ = step_on(run, step, PidState(), LATE + 6)
    assert_same(ctl.on_frame(frame, 0.0), fresh, frame)


def test_a_lower_seq_after_staleness_is_taken_as_a_restarted_source(run: Run) -> None:
    ctl = controller(run)
    ctl.on_frame(make_frame(run, 0, seq=500), 0.0)
    restarted = make_frame(run, 1, seq=1)
    assert not ctl.accepts(restarted)
    ctl.on_stale(1.0)
    assert ctl.accepts(restarted)
    assert ctl.on_frame(restarted, 1.1).telemetry.status == "ok"
    assert not ctl.accepts(make_frame(run, 1, seq=1))


class Spoiled:
    """The real step of r1, with one field of its result made non-finite while ``field`` is set."""

    BAD: ClassVar[dict[str, Any]] = {
        "v": math.nan,
        "w": math.nan,
        "s": math.nan,
        "u": (0.0, math.nan),
        "a_rot": math.inf,
    }

    def __init__(self, run: Run, field: str | None) -> None:
        self.real = agent_step(run)
        self.field = field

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
    ) -> tuple[StepResult, PidState]:
        result, next_state = self.real(
            state,
            stamp,
            robots,
            targets,
            present,
            active,
            ghosts=ghosts,
            target_speeds=target_speeds,
            progress=progress,
        )
        if self.field is None:
            return result, next_state
        return result._replace(**{self.field: self.BAD[self.field]}), next_state


@pytest.mark.parametrize("field", sorted(Spoiled.BAD))
def test_a_non_finite_number_gives_a_zero_fault(run: Run, field: str) -> None:
    ctl = controller(run, step=Spoiled(run, field))
    out = ctl.on_frame(make_frame(run, LATE), 0.0)
    assert_zero(out, "fault", LATE)
    assert field in out.telemetry.reason
    numbers = msgspec.structs.asdict(out.telemetry)
    flat = [x for v in numbers.values() if isinstance(v, float | tuple) for x in np.ravel(v)]
    assert all(math.isfinite(x) for x in flat)
    assert ctl.faults == 1


def test_a_fault_restarts_the_pid(run: Run) -> None:
    spoiled = Spoiled(run, None)
    ctl, step = controller(run, step=spoiled), agent_step(run)
    for k in range(LATE, LATE + 5):
        ctl.on_frame(make_frame(run, k), 0.0)
    spoiled.field = "w"
    assert_zero(ctl.on_frame(make_frame(run, LATE + 5), 0.0), "fault", LATE + 5)
    spoiled.field = None
    frame = make_frame(run, LATE + 6)
    fresh, _ = step_on(run, step, PidState(), LATE + 6)
    assert_same(ctl.on_frame(frame, 0.0), fresh, frame)


def test_the_agent_step_is_the_one_guarded(run: Run, monkeypatch: pytest.MonkeyPatch) -> None:
    """Monkeypatching the step builder (fleet.control.agent.robot_step) reaches the controller."""
    monkeypatch.setattr("robot_agent.controller.robot_step", lambda *args: Spoiled(run, "v"))
    out = Controller(run.team, "r1").on_frame(make_frame(run, LATE), 0.0)
    assert_zero(out, "fault", LATE)


def test_a_step_that_raises_gives_a_zero_fault(run: Run) -> None:
    def broken(*args: object, **kwargs: object) -> tuple[StepResult, PidState]:
        raise ValueError("degenerate hull")

    out = controller(run, step=broken).on_frame(make_frame(run, LATE), 0.0)
    assert_zero(out, "fault", LATE)
    assert "degenerate hull" in out.telemetry.reason


def test_stopping_gives_a_zero_command_without_a_frame(run: Run) -> None:
    ctl = controller(run)
    ctl.on_frame(make_frame(run, LATE), 0.0)
    assert_zero(ctl.on_stop(), "stopped", -1)


def test_every_command_has_the_next_seq_and_its_telemetry_the_same(run: Run) -> None:
    ctl = controller(run)
    outs = [
        ctl.on_stale(1.0),
        ctl.on_frame(make_frame(run, 1), 2.0),
        ctl.on_frame(make_frame(run, 2, absent={"r1"}), 2.0),
        ctl.on_stop(),
    ]
    assert [o.command.seq for o in outs] == [0, 1, 2, 3]
    assert [o.telemetry.seq for o in outs] == [0, 1, 2, 3]


def test_outputs_survive_the_wire(run: Run) -> None:
    ctl = controller(run)
    out = ctl.on_frame(make_frame(run, LATE, absent={"r2"}), 0.0, dropped=3)
    assert msgspec.msgpack.decode(encode(out.command), type=Command) == out.command
    telemetry = msgspec.msgpack.decode(encode(out.telemetry), type=Telemetry)
    assert telemetry == out.telemetry
    assert telemetry.dropped == 3
    assert telemetry.compute_us > 0.0


# ---- order = angular: the slots of the first frame with every robot ---------------------

K_LAB = 300  # a frame of the lab-room run where the filter changes r1's command


def _swapped(run: Run, k: int, a: str, b: str) -> Frame:
    """Frame ``k`` with robots ``a`` and ``b`` swapped: another cyclic order around q_c."""
    frame = make_frame(run, k)
    where = {body.id: body for body in frame.bodies}
    bodies = [
        msgspec.structs.replace(where[b], id=a)
        if body.id == a
        else msgspec.structs.replace(where[a], id=b)
        if body.id == b
        else body
        for body in frame.bodies
    ]
    return msgspec.structs.replace(frame, bodies=bodies)


def test_angular_slots_come_from_the_first_frame_with_every_robot(lab: Run) -> None:
    """Before a frame has every robot, the agent cannot know its slot: a zero, "missing".
    The first complete frame fixes the slots, once: a later frame without a teammate is
    driven with the present mask, and one in which the robots stand in another order keeps
    the slots."""
    assert lab.team.control.order == "angular"
    ctl, k = controller(lab, "r1"), K_LAB
    out = ctl.on_frame(make_frame(lab, k, absent={"r3"}), 0.0)
    assert_zero(out, "missing", k)
    assert "order = angular" in out.telemetry.reason
    out = ctl.on_frame(make_frame(lab, k + 1, invalid={"r4"}), 0.0)
    assert_zero(out, "missing", k + 1)
    assert ctl.slots is None
    slots = first_frame_slots("angular", robot_rows(lab, k + 2), target_rows(lab, k + 2))
    assert slots == (3, 2, 1, 0)  # the premise: not the list order
    step = agent_step(lab, "r1", slots)
    frame = make_frame(lab, k + 2)
    fresh, state = step_on(lab, step, PidState(), k + 2)
    assert_same(ctl.on_frame(frame, 0.0), fresh, frame)
    assert ctl.slots == slots
    listed, _ = step_on(lab, agent_step(lab, "r1"), PidState(), k + 2)
    assert (listed.v, listed.w) != (fresh.v, fresh.w)
    # r3 absent after the slots are known: the step runs with the present mask
    frame = make_frame(lab, k + 3, absent={"r3"})
    masked, state = step_on(lab, step, state, k + 3, (True, True, False, True))
    assert_same(ctl.on_frame(frame, 0.0), masked, frame)
    # r2 and r4 swapped: recomputed, the slots would differ; they stay
    frame = _swapped(lab, k + 4, "r2", "r4")
    rows = robot_rows(lab, k + 4)
    rows[1], rows[3] = rows[3], rows[1]
    other = first_frame_slots("angular", rows, target_rows(lab, k + 4))
    assert other != slots
    kept, _ = step(state, frame.stamp, rows, target_rows(lab, k + 4))
    moved, _ = agent_step(lab, "r1", other)(state, frame.stamp, rows, target_rows(lab, k + 4))
    assert (moved.v, moved.w) != (kept.v, kept.w)
    assert_same(ctl.on_frame(frame, 0.0), kept, frame)
    assert ctl.slots == slots


def test_the_controller_runs_the_safety_filter_and_reports_it(lab: Run) -> None:
    """lab-room with the paper's law: the filter changes r1's command; the controller sends
    the filtered command and its telemetry says by how much."""
    ctl, state = controller(lab, "r1"), PidState()
    slots = first_frame_slots("angular", robot_rows(lab, K_LAB), target_rows(lab, K_LAB))
    step = agent_step(lab, "r1", slots)
    unfiltered_team = load_team(LAB_ROOM, [*LAB_ROOM_HULL, "safety.enabled=false"])
    unfiltered = team_step(unfiltered_team, 0, slots)
    for k in range(K_LAB, K_LAB + 10):
        frame = make_frame(lab, k)
        out = ctl.on_frame(frame, now=0.0)
        law, _ = step_on(lab, unfiltered, state, k)
        result, state = step_on(lab, step, state, k)
        assert_same(out, result, frame)
        # the premise: the filter is on and changes the law's command, by dv and dw
        assert out.telemetry.safety_active
        assert not out.telemetry.safety_infeasible
        assert (result.v - law.v, result.w - law.w) == (result.safety_dv, result.safety_dw)
        assert (result.v, result.w) != (law.v, law.w)
    assert ctl.pid == state


def test_a_robot_out_of_the_active_set_gets_a_zero_inactive(run: Run) -> None:
    ctl = controller(run, "r2")
    frame = msgspec.structs.replace(make_frame(run, LATE), active=["r1", "r3", "r4", "r5"])
    out = ctl.on_frame(frame, 0.0)
    assert_zero(out, "inactive", LATE)
    assert "'r2'" in out.telemetry.reason
    assert "active set" in out.telemetry.reason


def test_the_pid_starts_over_after_an_inactive_frame(run: Run) -> None:
    ctl, step, state = controller(run), agent_step(run), PidState()
    for k in range(LATE, LATE + 5):
        _, state = step_on(run, step, state, k)
        ctl.on_frame(make_frame(run, k), 0.0)
    assert ctl.pid == state
    out = ctl.on_frame(msgspec.structs.replace(make_frame(run, LATE + 5), active=["r2", "r3"]), 0.0)
    assert_zero(out, "inactive", LATE + 5)
    back = ctl.on_frame(make_frame(run, LATE + 6), 0.0)
    fresh, _ = step_on(run, step, PidState(), LATE + 6)
    carried, _ = step_on(run, step, state, LATE + 6)
    assert (back.command.v, back.command.w) == (fresh.v, fresh.w)
    assert (fresh.v, fresh.w) != (carried.v, carried.w)


def test_an_active_robot_steps_with_the_active_set(run: Run) -> None:
    ctl, step = controller(run, "r1"), agent_step(run, "r1")
    frame = msgspec.structs.replace(make_frame(run, LATE), active=["r1", "r3", "r4", "r5", "x"])
    out = ctl.on_frame(frame, 0.0)
    mask = (True, False, True, True, True)
    want, _ = step(
        PidState(), frame.stamp, robot_rows(run, LATE), target_rows(run, LATE), None, mask
    )
    assert_same(out, want, frame)
    full, _ = step_on(run, step, PidState(), LATE)
    assert want.desired != full.desired  # the 4-robot formation, not the 5-robot one


def test_every_telemetry_names_the_fleet_file_the_agent_runs(run: Run) -> None:
    ctl = controller(run)
    expected = team_hash(run.team)
    outs = [
        ctl.on_stale(now=1.0),
        ctl.on_frame(make_frame(run, LATE), now=2.0),
        ctl.on_estopped(make_frame(run, LATE + 1), 2.02, "guard: estopped (x)"),
        ctl.on_stop(),
    ]
    assert [o.telemetry.status for o in outs] == ["stale", "ok", "estopped", "stopped"]
    assert {o.telemetry.team_hash for o in outs} == {expected}
    changed = run.team._replace(control=msgspec.structs.replace(run.team.control, kp=9.0))
    assert Controller(changed, "r1").on_stop().telemetry.team_hash != expected


def test_non_finite_names_each_bad_number_and_no_finite_one_whose_sum_overflows() -> None:
    from robot_agent.controller import _non_finite

    good = step_numbers(
        StepResult(0.1, 0.2, (0.0, 0.0), (0.1, 0.2), 1.0, (1.0, 2.0), (1.0, 2.0), (0.0, 0.0),
                   0.3, PidTerms((0.1, 0.1), (0.1, 0.1), (0.1, 0.1)))
    )  # fmt: skip
    state = PidState()
    assert _non_finite(good, state, 12.0) == []
    assert _non_finite(good | {"v": math.nan, "g": (1.0, math.inf)}, state, 12.0) == ["v", "g"]
    assert _non_finite(good, state, math.nan) == ["compute_us"]
    huge = good | {"u": (1.7e308, 1.7e308), "s": 1.7e308}  # finite, their sum is not
    assert _non_finite(huge, state, 12.0) == []
    assert _non_finite(good | {"v": "fast"}, state, 12.0) == ["v"]  # type: ignore[arg-type]


def test_an_occluded_teammate_reaches_the_step_as_a_ghost_until_drop_after(run: Run) -> None:
    """r3 occluded from frame LATE + 1: r1's step gets it at its last valid pose, its body
    grown by v_max times the frame time since, until drop_after; then no more."""
    seen: list[tuple[Ghost, ...]] = []
    real = agent_step(run)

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
        seen.append(tuple(ghosts))
        return real(
            state,
            stamp,
            robots,
            targets,
            present,
            active,
            ghosts=ghosts,
            target_speeds=target_speeds,
            progress=progress,
        )

    ctl = Controller(run.team, "r1", start=0.0, step=step, drop_after=0.1, wall=lambda: WALL)
    ctl.on_frame(make_frame(run, LATE), now=0.0)
    for k in range(LATE + 1, LATE + 10):
        ctl.on_frame(make_frame(run, k, invalid={"r3"}), now=0.0)
    last = robot_rows(run, LATE)[2]
    v_max, radius = run.team.control.v_max, run.team.robots[2].spec.body_radius
    assert seen[0] == ()
    for k, ghosts in zip(range(LATE + 1, LATE + 10), seen[1:], strict=True):
        age = float(run.times[k] - run.times[LATE])
        if age <= 0.1:
            assert ghosts == (occluded_body(last, age, v_max, radius, 2),)
        else:
            assert ghosts == ()
    assert seen[-1] == ()  # 9 frames at 50 Hz: past drop_after

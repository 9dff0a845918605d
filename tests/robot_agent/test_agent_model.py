"""tests.agent_model, the tests' pure-step model of an agent, against the agent's Controller.

The live tests check every command an agent sent against this model, bit for bit; here the
model meets the controller itself on one stream with each case it has to follow: a skipped
frame, a stale period with lost frames (the PID restarts) and one without (it carries on), a
frame without this robot (a zero, then a fresh PID) and skipped frames beyond the window;
and, with order = angular and the safety filter at work (lab-room), the zeros before the
first frame with every robot, the slots of that frame, and the filtered commands.
"""

from __future__ import annotations

import msgspec

from fleet.config.loader import load_team
from fleet.wire.messages import Command, Frame
from robot_agent.controller import Controller
from tests.agent_model import AgentModel, check_answers, check_stream
from tests.robot_agent.helpers import LAB_ROOM, LAB_ROOM_HULL, Run, make_frame

K = 400  # a frame of the lockstep run with unsaturated commands


def _stream(run: Run) -> tuple[dict[int, Frame], list[Command]]:
    """r2's controller through the cases, on a fake monotonic clock."""
    controller = Controller(run.team, "r2", start=0.0)
    frames = {k: make_frame(run, k) for k in range(K, K + 30)}
    frames[K + 20] = make_frame(run, K + 20, absent=["r2"])
    commands = [controller.on_stale(0.1).command]  # stale before the first frame
    now = 0.2

    def take(*ks: int) -> None:
        nonlocal now
        for k in ks:
            commands.append(controller.on_frame(frames[k], now).command)
            now += 0.02

    take(*range(K, K + 10))
    take(K + 11, K + 12, K + 13)  # K + 10 skipped: within the window
    commands.append(controller.on_stale(now + 0.1).command)
    take(K + 18)  # stale, and frames lost: the PID starts over
    commands.append(controller.on_stale(now + 0.1).command)
    take(K + 19)  # stale, no frame lost: the PID carries on
    take(K + 20, K + 21)  # r2 absent: a zero, then a fresh PID
    take(K + 25, K + 26)  # frames skipped beyond the window, not stale: the PID carries on
    return frames, commands


def test_the_model_gives_every_command_of_the_controller_bit_for_bit(run: Run) -> None:
    frames, commands = _stream(run)
    answered = [c for c in commands if c.frame_seq >= 0]
    assert check_stream(run.team, "r2", frames, commands) == (len(answered), [])
    zero = next(c for c in answered if c.frame_seq == K + 20)
    assert (zero.v, zero.w) == (0.0, 0.0)


def test_the_model_tells_a_carried_pid_from_a_fresh_one(run: Run) -> None:
    """The stream's cases matter: a PID restarted at each frame gives other commands, and a
    command changed by 1e-15 does not pass."""
    frames, commands = _stream(run)
    answered = [c for c in commands if c.frame_seq >= 0]
    fresh = [
        c
        for c in answered
        if (c.v, c.w) != AgentModel(run.team, "r2").answer(frames[c.frame_seq])[:2]
    ]
    assert len(fresh) > 10
    # Without the stale zeros, a gap beyond the window may or may not have restarted the PID
    # (an agent held off the CPU goes stale by the wall clock and sends none): both pass there.
    _, blind = check_stream(run.team, "r2", frames, answered)
    assert blind == []
    k = commands.index(next(c for c in commands if c.frame_seq == K + 5))
    changed = list(commands)
    changed[k] = msgspec.structs.replace(commands[k], v=commands[k].v + 1e-15)
    _, wrong = check_stream(run.team, "r2", frames, changed)
    assert len(wrong) == 1
    assert wrong[0].startswith(f"r2 frame {K + 5}:")


def test_the_answers_alone_check_out_when_staleness_is_unknown(run: Run) -> None:
    """Without the stale zeros (a recording or the monitor's series), the model tries both
    after a gap beyond the window: the one lost-frame restart and the skip without one."""
    frames, commands = _stream(run)
    answers = {c.frame_seq: (c.v, c.w) for c in commands if c.frame_seq >= 0}
    checked, ambiguous, wrong = check_answers(run.team, "r2", frames, answers)
    assert (checked, wrong) == (len(answers), [])
    assert ambiguous == 2  # K + 18 (the controller restarted) and K + 25 (it did not)


K_LAB = 300  # a frame of the lab-room run where the filter changes r1's command


def _angular_stream(lab: Run) -> tuple[Controller, dict[int, Frame], list[Command]]:
    """r1's controller on lab-room (order = angular, filter on): teammates missing at first."""
    controller = Controller(lab.team, "r1", start=0.0)
    frames = {k: make_frame(lab, k) for k in range(K_LAB, K_LAB + 30)}
    frames[K_LAB] = make_frame(lab, K_LAB, absent=["r3"])
    frames[K_LAB + 1] = make_frame(lab, K_LAB + 1, invalid=["r2"])
    frames[K_LAB + 8] = make_frame(lab, K_LAB + 8, absent=["r4"])
    commands = [controller.on_stale(0.1).command]
    now = 0.2
    for k in [*range(K_LAB, K_LAB + 12), K_LAB + 20, K_LAB + 21]:
        commands.append(controller.on_frame(frames[k], now).command)
        now += 0.02
        if k == K_LAB + 11:  # stale, and frames lost: the PID starts over
            commands.append(controller.on_stale(now + 0.1).command)
    return controller, frames, commands


def test_the_model_follows_angular_slots_and_the_filter_bit_for_bit(lab: Run) -> None:
    controller, frames, commands = _angular_stream(lab)
    answered = [c for c in commands if c.frame_seq >= 0]
    assert check_stream(lab.team, "r1", frames, commands) == (len(answered), [])
    # no slots before a frame with every robot: zeros; the slots of the first one after
    assert [(c.v, c.w) for c in answered[:2]] == [(0.0, 0.0), (0.0, 0.0)]
    assert all(c.v != 0.0 for c in answered[2:])
    model = AgentModel(lab.team, "r1")
    for c in commands:
        if c.frame_seq >= 0:
            model.answer(frames[c.frame_seq])
    assert model.slots == controller.slots == (3, 2, 1, 0)
    # The premise: a model in list order, or without the filter, gives other commands here
    # (but for the first zeros, and, without the filter, the last two frames, where each
    # target's speed bound comes from 0.25 s of its motion and the filter leaves r1 alone).
    for overrides, agree in ((["control.order=listed"], 3), (["safety.enabled=false"], 4)):
        other = load_team(LAB_ROOM, [*LAB_ROOM_HULL, *overrides])
        _, wrong = check_stream(other, "r1", frames, commands)
        assert len(wrong) >= len(answered) - agree, overrides
    answers = {c.frame_seq: (c.v, c.w) for c in answered}
    checked, _, wrong = check_answers(lab.team, "r1", frames, answers)
    assert (checked, wrong) == (len(answers), [])


def test_the_model_follows_the_active_set_bit_for_bit(run: Run) -> None:
    """Frames whose active ids leave r4 out, then r2 itself (a zero, then a fresh PID), then
    every robot again: the model gives each command of r2's controller."""
    controller = Controller(run.team, "r2", start=0.0)
    frames = {k: make_frame(run, k) for k in range(K, K + 12)}
    for k in range(K + 3, K + 6):
        frames[k] = msgspec.structs.replace(frames[k], active=["r1", "r2", "r3", "r5"])
    frames[K + 7] = msgspec.structs.replace(frames[K + 7], active=["r1", "r3", "r4", "r5"])
    commands = [
        controller.on_frame(frames[k], 0.2 + 0.02 * n).command for n, k in enumerate(frames)
    ]
    assert check_stream(run.team, "r2", frames, commands) == (len(commands), [])
    assert (commands[7].v, commands[7].w) == (0.0, 0.0)
    full = AgentModel(run.team, "r2")
    blind = [full.answer(msgspec.structs.replace(frames[k], active=None)) for k in frames]
    differ = [
        k
        for n, k in enumerate(frames)
        if (blind[n].v, blind[n].w) != (commands[n].v, commands[n].w)
    ]
    assert K + 3 in differ  # the 4-robot formation's commands are not the 5-robot ones


def _placed(frame: Frame, robot: str, x: float, y: float) -> Frame:
    """``frame`` with ``robot``'s body at ``(x, y)`` (if it is valid there)."""
    bodies = [
        msgspec.structs.replace(b, x=x, y=y) if b.id == robot and b.valid else b
        for b in frame.bodies
    ]
    return msgspec.structs.replace(frame, bodies=bodies)


def test_the_model_follows_the_ghost_of_an_occluded_teammate(lab: Run) -> None:
    """lab-room (the filter at work): r2 stands 0.8 m beside r1, then is occluded for 40
    frames. The model gives every command, and the ghost mattered: without it (drop_after 0)
    r1 drives otherwise."""
    k0 = 150
    x, y = float(lab.robots[k0, 0, 0]) + 0.8, float(lab.robots[k0, 0, 1])
    frames = {
        k: _placed(make_frame(lab, k, invalid=["r2"] if k > k0 + 5 else []), "r2", x, y)
        for k in range(k0, k0 + 45)
    }

    def commands(drop_after: float) -> list[Command]:
        controller = Controller(lab.team, "r1", start=0.0, drop_after=drop_after)
        return [controller.on_frame(frames[k], 0.02 * n).command for n, k in enumerate(frames)]

    sent = commands(2.0)
    assert check_stream(lab.team, "r1", frames, sent) == (len(sent), [])
    without = commands(0.0)
    assert [(c.v, c.w) for c in sent] != [(c.v, c.w) for c in without]

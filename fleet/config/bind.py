"""The one binder from a validated file to the control's parameters: a scenario's, fleet
file's or team's ``[control]``, ``[safety]``, ``[arena]`` and ``[[obstacles]]`` become the
:mod:`fleet.control.params` types, whose defaults the schema already holds. A process binds
once and hands the step its parameters (:func:`fleet.control.agent.robot_step`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import TypeAlias

from fleet.config.schema import Control, FleetFile, Scenario, Team
from fleet.control.agent import AgentStep, robot_step
from fleet.control.params import DEFAULT_GAINS, ControlParams, Gains, SafetyParams
from fleet.control.robots import RobotModel
from fleet.control.shared import StepShare

__all__ = [
    "Room",
    "body_radii",
    "control_params",
    "robot_params",
    "safety_params",
    "team_step",
]

Room: TypeAlias = Scenario | FleetFile | Team
"""What holds a team's settings: its ``[control]``, ``[safety]``, ``[arena]``, ``[[obstacles]]``
and robots."""


def control_params(
    control: Control, model: RobotModel | None = None, room: Room | None = None
) -> ControlParams:
    """The step's parameters from a file's [control] table; absent gains take defaults.

    With a robot's ``model``, the speed limits are the lower of [control]'s and the model's:
    an agent never asks its base for more than the base runs. With the ``room`` (a scenario
    or a team: its ``[safety]``, ``[arena]`` and ``[[obstacles]]``), the safety filter is on
    unless ``[safety] enabled = false``.
    """
    given = {
        f.name: getattr(control, f.name)
        for f in dataclasses.fields(Gains)
        if getattr(control, f.name, None) is not None
    }
    return ControlParams(
        d=control.d,
        method=control.method,
        d0=control.d0,
        center_radius=control.center_radius,
        gains=dataclasses.replace(DEFAULT_GAINS, **given),
        v_max=control.v_max if model is None else min(control.v_max, model.v_max),
        w_max=control.w_max if model is None else min(control.w_max, model.w_max),
        order=control.order,
        safety=None if room is None else safety_params(room),
    )


def safety_params(room: Room) -> SafetyParams | None:
    """The filter's parameters from a file's ``[safety]``, ``[arena]`` and ``[[obstacles]]``;
    None when ``[safety] enabled = false``."""
    s = room.safety
    if not s.enabled:
        return None
    return SafetyParams(
        margin=s.margin,
        target_radius=s.target_radius,
        target_speed_max=s.target_speed_max,
        gamma=s.gamma,
        arena=None if room.arena is None else room.arena.bounds,
        obstacles=tuple((o.center[0], o.center[1], o.radius) for o in room.obstacles),
    )


def robot_params(room: Room) -> tuple[ControlParams, ...]:
    """Each robot's parameters, in robot order: the room's ``[control]`` with the robot's own
    model limits, and the room's safety filter."""
    return tuple(control_params(room.control, r.spec, room) for r in room.robots)


def body_radii(room: Room) -> list[float]:
    """The robots' body radii (m), in robot order."""
    return [r.spec.body_radius for r in room.robots]


def team_step(
    room: Room, index: int, slots: Sequence[int] | None = None, share: StepShare | None = None
) -> AgentStep:
    """The step of robot ``index`` of ``room`` as its agent runs it, bound and built in one
    call; ``slots`` and ``share`` as :func:`fleet.control.agent.robot_step`'s."""
    params = control_params(room.control, room.robots[index].spec, room)
    return robot_step(params, body_radii(room), index, slots, share)

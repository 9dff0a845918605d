"""The parameters of one agent's step: gains, limits, the method, and how a file's
``[control]`` table becomes them."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, get_args

from fleet.control.robots import WAFFLE_PI, RobotModel
from fleet.control.safety import SafetyParams

if TYPE_CHECKING:  # the schema is only a type here: fleet.control imports no file code
    from typing import TypeAlias

    from fleet.config.schema import Control, FleetFile, Scenario, Team

    Room: TypeAlias = Scenario | FleetFile | Team

__all__ = [
    "DEFAULT_GAINS",
    "ControlParams",
    "Gains",
    "Method",
    "Order",
    "control_params",
    "safety_params",
]

Method = Literal["hull", "center", "clearance"]
"""Controller variant: ``"hull"`` scales to the targets' convex hull (the paper's law),
``"center"`` keeps a fixed radius around the group's centre (the baseline the paper compares
against), ``"clearance"`` puts the goal where the same ray is at true distance d from the hull."""

Order = Literal["angular", "listed"]
"""Slot assignment: ``"angular"``, the robots' cyclic order around q_c at the first frame;
``"listed"``, the robot list's order (the paper's)."""


@dataclass(frozen=True)
class Gains:
    """Controller gains; the defaults are the project's tuned values (see docs/tuning.md)."""

    kp: float = 3.0  # 1/s, proportional gain on u_i
    ki: float = 0.5  # 1/s^2, integral gain
    kd: float = 0.3  # derivative gain (on the filtered du_i/dt)
    kv: float = 1.0  # linear mapping gain of eq. 13
    kw: float = 16.0  # 1/m, angular mapping gain of eq. 13
    i_max: float = 0.35  # m*s, anti-windup bound on the integral's norm
    d_tau: float = 0.1  # s, derivative filter time constant


DEFAULT_GAINS = Gains()


@dataclass(frozen=True)
class ControlParams:
    """Everything one agent's step needs besides its state and the frame."""

    d: float  # m, social safety distance to the target hull
    method: Method = "hull"
    d0: float = 1.0  # m, reference circle radius
    center_radius: float = 1.5  # m, formation radius of the "center" baseline
    gains: Gains = DEFAULT_GAINS
    v_max: float = WAFFLE_PI.v_max  # m/s
    w_max: float = WAFFLE_PI.w_max  # rad/s
    order: Order = "listed"
    safety: SafetyParams | None = None  # None: the command goes out as the law gives it

    def __post_init__(self) -> None:
        for name in ("d", "d0", "center_radius", "v_max", "w_max"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"ControlParams.{name} must be finite and > 0, got {value}")
        if self.method not in get_args(Method):
            raise ValueError(
                f"ControlParams.method must be one of {get_args(Method)}, got {self.method!r}"
            )
        if self.order not in get_args(Order):
            raise ValueError(
                f"ControlParams.order must be one of {get_args(Order)}, got {self.order!r}"
            )


def control_params(
    control: Control, model: RobotModel | None = None, room: Room | None = None
) -> ControlParams:
    """The step's parameters from a scenario's [control] table; absent gains take defaults.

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

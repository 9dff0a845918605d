"""The parameters of one agent's step, each default and each choice written once: the schema
of the files (:mod:`fleet.config.schema`) takes its defaults and Literals from here, and
:mod:`fleet.config.bind` maps a validated file to these types. Plain numbers, no numpy: reading
a file imports this module (robot-guard loads a fleet file with zenoh and msgspec only)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, get_args

from fleet.control.robots import WAFFLE_PI

__all__ = [
    "DEFAULT_GAINS",
    "LOOKAHEAD",
    "ControlParams",
    "Gains",
    "Method",
    "Order",
    "SafetyParams",
]

Method = Literal["hull", "center", "clearance"]
"""Controller variant: ``"hull"`` scales to the targets' convex hull (the paper's law),
``"center"`` keeps a fixed radius around the group's centre (the baseline the paper compares
against), ``"clearance"`` puts the goal where the same ray is at true distance d from the hull."""

Order = Literal["angular", "listed"]
"""Slot assignment: ``"angular"``, the robots' cyclic order around q_c at the first frame;
``"listed"``, the robot list's order (the paper's)."""

LOOKAHEAD = 0.05  # m, distance of the look-ahead point in front of the wheel axle's centre


@dataclass(frozen=True)
class Gains:
    """Controller gains; the defaults are the project's tuned values (see docs/tuning.md). The
    PID (:func:`fleet.control.pid.pid_step`) reads ``kp``, ``ki``, ``kd``, ``i_max`` and
    ``d_tau``; the unicycle mapping ``kv`` and ``kw``."""

    kp: float = 3.0  # 1/s, proportional gain on u_i
    ki: float = 0.5  # 1/s^2, integral gain
    kd: float = 0.3  # derivative gain (on the filtered du_i/dt)
    kv: float = 1.0  # linear mapping gain of eq. 13
    kw: float = 16.0  # 1/m, angular mapping gain of eq. 13
    i_max: float = 0.35  # m*s, anti-windup bound on the integral's norm; math.inf for none
    d_tau: float = 0.1  # s, derivative filter time constant; 0 for the raw difference


DEFAULT_GAINS = Gains()


@dataclass(frozen=True)
class SafetyParams:
    """What the safety filter (:mod:`fleet.control.safety`) guarantees and assumes; lengths in
    m, speeds in m/s, ``gamma`` in 1/s. A step without a filter has ``safety = None``."""

    margin: float = 0.05  # m, added to every contact distance
    target_radius: float = 0.22  # m, radius of a target body without its own
    target_speed_max: float = 0.3  # m/s, the bound assumed for every target's speed
    gamma: float = 4.0  # 1/s, barrier gain: how fast a robot may close in on a contact
    lookahead: float = LOOKAHEAD  # m
    arena: tuple[float, float, float, float] | None = None  # x_min, x_max, y_min, y_max
    obstacles: tuple[tuple[float, float, float], ...] = ()  # static discs (x, y, radius)

    def __post_init__(self) -> None:
        for name in ("margin", "target_speed_max"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"SafetyParams.{name} must be finite and >= 0, got {value}")
        for name in ("target_radius", "gamma", "lookahead"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"SafetyParams.{name} must be finite and > 0, got {value}")


@dataclass(frozen=True)
class ControlParams:
    """Everything one agent's step needs besides its state and the frame. The defaults are
    a file's: a ``[control]`` table that names no ``method`` runs ``"clearance"``, and one that
    names no ``order`` ``"angular"``."""

    d: float  # m, social safety distance to the target hull
    method: Method = "clearance"
    d0: float = 1.0  # m, reference circle radius
    center_radius: float = 1.5  # m, formation radius of the "center" baseline
    gains: Gains = DEFAULT_GAINS
    v_max: float = WAFFLE_PI.v_max  # m/s
    w_max: float = WAFFLE_PI.w_max  # rad/s
    order: Order = "angular"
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

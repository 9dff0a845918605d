"""Physical constants of the robot models the fleet drives, each named once with its unit, and
what a model's base does with a velocity command."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

ModelName = Literal["waffle_pi", "waffle", "burger"]


@dataclass(frozen=True)
class RobotModel:
    """Velocity limits, command resolution and body size of one robot type."""

    name: ModelName
    v_max: float  # m/s, largest linear speed the base accepts
    w_max: float  # rad/s, largest turn rate the base accepts
    body_radius: float  # m, radius of the circle that bounds the footprint
    characteristic_radius: float  # m, R in the paper's V_i = sqrt(v^2 + (R w)^2)
    counts_per_unit: int = 100  # the base takes int(v * 100) in 0.01 m/s (and 0.01 rad/s)

    def executed(self, v: float, w: float) -> tuple[float, float]:
        """The ``(v, w)`` the base really runs for a command ``(v, w)``.

        The TurtleBot3 node hands the OpenCR board ``static_cast<int32_t>(v * 100)``: a
        truncation toward zero to 0.01 m/s and 0.01 rad/s (so 0.009 is 0 and -0.019 is -0.01),
        which the firmware then bounds by the model's limits.
        """
        k = self.counts_per_unit
        qv, qw = math.trunc(v * k) / k, math.trunc(w * k) / k
        return (min(max(qv, -self.v_max), self.v_max), min(max(qw, -self.w_max), self.w_max))


# TurtleBot3 limits as set by its firmware and ROBOTIS' e-manual; the body radius bounds the
# footprint (Waffle Pi 281 mm x 306 mm) and is the 0.22 m used for collisions. V_i uses the
# same radius: R * w is then the fastest speed of any point of the body due to turning.
WAFFLE_PI = RobotModel(
    "waffle_pi", v_max=0.26, w_max=1.82, body_radius=0.22, characteristic_radius=0.22
)
WAFFLE = RobotModel("waffle", v_max=0.26, w_max=1.82, body_radius=0.22, characteristic_radius=0.22)
BURGER = RobotModel(
    "burger", v_max=0.22, w_max=2.84, body_radius=0.105, characteristic_radius=0.105
)

MODELS: dict[str, RobotModel] = {m.name: m for m in (WAFFLE_PI, WAFFLE, BURGER)}
DEFAULT_MODEL: ModelName = "waffle_pi"  # the paper's robots

# Collisions are counted against two Waffle Pi bodies touching: centers closer than this.
COLLISION_DISTANCE = 2 * WAFFLE_PI.body_radius  # m

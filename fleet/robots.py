"""Physical constants of the robot models the fleet drives, each named once with its unit."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RobotModel:
    """Velocity limits and body size of one robot type."""

    name: str
    v_max: float  # m/s, largest linear speed the base accepts
    w_max: float  # rad/s, largest turn rate the base accepts
    body_radius: float  # m, radius of the circle that bounds the footprint
    characteristic_radius: float  # m, R in the paper's V_i = sqrt(v^2 + (R w)^2)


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

MODELS = {m.name: m for m in (WAFFLE_PI, WAFFLE, BURGER)}

# Collisions are counted against two Waffle Pi bodies touching: centers closer than this.
COLLISION_DISTANCE = 2 * WAFFLE_PI.body_radius  # m

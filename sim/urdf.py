"""TurtleBot3 bodies (Burger, Waffle, Waffle Pi) as URDF text built from primitive shapes.

pybullet_data ships no TurtleBot3, and ROBOTIS' own description uses STL meshes; a box chassis,
two cylinder wheels and sphere casters with the published dimensions and masses are all the
physics world needs (it measures contacts and drives the wheels), and they load anywhere.

The details are in docs/physics.md, "TurtleBot3 bodies as URDF".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from fleet.control.robots import ModelName


@dataclass(frozen=True)
class Geometry:
    """One TurtleBot3 model's body, m and kg; x forward, y left, z up, origin on the floor
    below the middle of the wheel axle."""

    name: ModelName
    length: float  # published L (x)
    width: float  # published W (y), over the wheels
    height: float  # published H (z)
    mass: float  # published weight with SBC, battery and sensors
    wheel_radius: float
    wheel_separation: float  # between the wheels' mid-planes
    wheel_width: float
    wheel_mass: float
    chassis_x: float  # the chassis box's centre, relative to the axle (negative: behind)
    casters: tuple[tuple[float, float], ...]  # (x, y) of each ball caster's contact
    caster_radius: float = 0.005
    caster_mass: float = 0.005
    clearance: float = 0.010  # chassis bottom above the floor (the URDF's base_joint)

    @property
    def chassis_width(self) -> float:
        """Between the wheels' inner faces, less 2 mm of play each side."""
        return self.wheel_separation - self.wheel_width - 0.004

    @property
    def chassis_mass(self) -> float:
        return self.mass - 2 * self.wheel_mass - len(self.casters) * self.caster_mass


GEOMETRIES: dict[str, Geometry] = {
    "burger": Geometry(
        name="burger",
        length=0.138,
        width=0.178,
        height=0.192,
        mass=1.0,
        wheel_radius=0.033,
        wheel_separation=0.160,
        wheel_width=0.018,
        wheel_mass=0.0285,
        chassis_x=-0.032,
        casters=((-0.081, 0.0),),
    ),
    "waffle": Geometry(
        name="waffle",
        length=0.281,
        width=0.306,
        height=0.141,
        mass=1.8,
        wheel_radius=0.033,
        wheel_separation=0.287,
        wheel_width=0.018,
        wheel_mass=0.0285,
        chassis_x=-0.064,
        casters=((-0.177, -0.064), (-0.177, 0.064)),
    ),
}
GEOMETRIES["waffle_pi"] = Geometry(**{**GEOMETRIES["waffle"].__dict__, "name": "waffle_pi"})


@dataclass(frozen=True)
class Motor:
    """A DYNAMIXEL's torque-speed line at 12 V (ROBOTIS e-manual)."""

    name: str
    stall_torque: float  # N m
    no_load_speed: float  # rad/s at the horn

    def max_torque(self, speed: float) -> float:
        """The torque the motor can give at wheel speed ``speed`` (rad/s), on the straight line
        from the stall torque at rest to zero at the no-load speed (never below 5 % of the
        stall torque, so a wheel held near the no-load speed still follows its command)."""
        share = 1.0 - abs(speed) / self.no_load_speed
        return self.stall_torque * max(share, 0.05)


_RPM = 2.0 * math.pi / 60.0
XL430_W250 = Motor("XL430-W250", stall_torque=1.5, no_load_speed=61 * _RPM)
XM430_W210 = Motor("XM430-W210", stall_torque=3.0, no_load_speed=77 * _RPM)
MOTORS: dict[str, Motor] = {"burger": XL430_W250, "waffle": XM430_W210, "waffle_pi": XM430_W210}

WHEEL_JOINTS = ("wheel_left_joint", "wheel_right_joint")


def _box_inertia(m: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    return (m * (y * y + z * z) / 12, m * (x * x + z * z) / 12, m * (x * x + y * y) / 12)


def _inertial(m: float, xyz: tuple[float, float, float], diag: tuple[float, float, float]) -> str:
    ixx, iyy, izz = diag
    return (
        f'<inertial><origin xyz="{xyz[0]:.6f} {xyz[1]:.6f} {xyz[2]:.6f}"/>'
        f'<mass value="{m:.6f}"/>'
        f'<inertia ixx="{ixx:.9g}" ixy="0" ixz="0" iyy="{iyy:.9g}" iyz="0" izz="{izz:.9g}"/>'
        "</inertial>"
    )


def urdf(model: str) -> str:
    """The URDF of TurtleBot3 ``model`` (``burger``, ``waffle``, ``waffle_pi``).

    Links: ``base_link`` (the chassis box and the wheels' outlines; the link's frame is on the
    floor below the axle's middle, x forward), ``wheel_left_link`` and ``wheel_right_link`` on
    continuous joints :data:`WHEEL_JOINTS` about +y (positive: forward), and one fixed sphere
    link per caster.
    """
    g = GEOMETRIES[model]
    chassis_h = g.height - g.clearance
    cz = g.clearance + chassis_h / 2
    box = (g.length, g.chassis_width, chassis_h)
    parts = [f'<?xml version="1.0"?>\n<robot name="turtlebot3_{g.name}">']
    r, w, m = g.wheel_radius, g.wheel_width, g.wheel_mass
    sides = (("left", g.wheel_separation / 2), ("right", -g.wheel_separation / 2))
    # The base's collision shapes are what other bodies meet: the chassis box, and each
    # wheel's cylinder (18 mm wide, out to the published width). The floor meets only the
    # wheel links' spheres and the casters (sim.physics filters the pairs).
    shapes = [
        f'<collision><origin xyz="{g.chassis_x} 0 {cz:.6f}"/>'
        f'<geometry><box size="{box[0]} {box[1]:.6f} {box[2]:.6f}"/></geometry></collision>'
    ] + [
        f'<collision><origin xyz="0 {y:.6f} {r}" rpy="{math.pi / 2} 0 0"/>'
        f'<geometry><cylinder radius="{r}" length="{w}"/></geometry></collision>'
        for _, y in sides
    ]
    parts.append(
        '<link name="base_link">'
        f'<visual><origin xyz="{g.chassis_x} 0 {cz:.6f}"/>'
        f'<geometry><box size="{box[0]} {box[1]:.6f} {box[2]:.6f}"/></geometry></visual>'
        + "".join(shapes)
        + _inertial(g.chassis_mass, (g.chassis_x, 0.0, cz), _box_inertia(g.chassis_mass, *box))
        + "</link>"
    )
    wheel_inertia = (m * (3 * r * r + w * w) / 12, m * r * r / 2, m * (3 * r * r + w * w) / 12)
    for side, y in sides:
        # A sphere of the wheel's radius: one contact point with the floor, exactly r below
        # the axle (a cylinder's edge contacts chatter and cost the solver more).
        parts.append(
            f'<link name="wheel_{side}_link">'
            f'<visual><origin rpy="{math.pi / 2} 0 0"/>'
            f'<geometry><cylinder radius="{r}" length="{w}"/></geometry></visual>'
            f'<collision><geometry><sphere radius="{r}"/></geometry></collision>'
            + _inertial(m, (0.0, 0.0, 0.0), wheel_inertia)
            + "</link>"
            f'<joint name="wheel_{side}_joint" type="continuous">'
            f'<parent link="base_link"/><child link="wheel_{side}_link"/>'
            f'<origin xyz="0 {y:.6f} {r}"/><axis xyz="0 1 0"/></joint>'
        )
    cr, cm = g.caster_radius, g.caster_mass
    for k, (x, y) in enumerate(g.casters):
        i = 2 * cm * cr * cr / 5
        parts.append(
            f'<link name="caster_{k}_link">'
            f'<collision><geometry><sphere radius="{cr}"/></geometry></collision>'
            + _inertial(cm, (0.0, 0.0, 0.0), (i, i, i))
            + "</link>"
            f'<joint name="caster_{k}_joint" type="fixed">'
            f'<parent link="base_link"/><child link="caster_{k}_link"/>'
            f'<origin xyz="{x} {y} {cr}"/></joint>'
        )
    parts.append("</robot>\n")
    return "\n".join(parts)


def write_urdf(model: str, directory: Path) -> Path:
    """Write ``turtlebot3_{model}.urdf`` into ``directory`` (made if missing); its path."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"turtlebot3_{model}.urdf"
    path.write_text(urdf(model))
    return path


def wheel_speeds(v: float, w: float, g: Geometry) -> tuple[float, float]:
    """The differential-drive inverse: the wheels' speeds (left, right), rad/s, for a body
    speed ``v`` m/s and turn rate ``w`` rad/s."""
    half = g.wheel_separation / 2
    return ((v - w * half) / g.wheel_radius, (v + w * half) / g.wheel_radius)


def body_speeds(left: float, right: float, g: Geometry) -> tuple[float, float]:
    """The differential drive: ``(v, w)`` of wheel speeds (left, right), rad/s."""
    r = g.wheel_radius
    return (r * (left + right) / 2, r * (right - left) / g.wheel_separation)

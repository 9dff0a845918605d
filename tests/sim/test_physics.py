"""The physics world: a robot drives and turns close to the kinematic unicycle after its
acceleration, two robots pushed together make an engine contact, a dynamic target can be
pushed and a kinematic one cannot."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("pybullet")

from fleet.config.loader import decode_scenario
from fleet.config.schema import Scenario
from fleet.control.unicycle import Pose, integrate
from sim.physics import PhysicsWorld, substeps_for


def scenario(robots: str, targets: str, extra: str = "") -> Scenario:
    text = f'name = "phys"\nduration = 10.0\nrate = 50.0\n{extra}\n[control]\nd = 1.5\n'
    return decode_scenario(text + robots + targets, "phys.toml")


THREE = """
[[robots]]
id = "r1"
pose = [0.0, 0.0, 0.0]
[[robots]]
id = "r2"
pose = [0.0, 2.0, 1.0]
[[robots]]
id = "r3"
pose = [0.0, -2.0, 0.5]
model = "burger"
"""
FAR_TARGET = '[[targets]]\nid = "t1"\npath = [[0.0, 6.0, 6.0]]\n'


def test_the_physics_step_is_at_most_1_240_s() -> None:
    assert substeps_for(50.0) == 5  # 250 Hz
    assert substeps_for(60.0) == 4  # 240 Hz exactly
    assert substeps_for(500.0) == 1
    with pytest.raises(ValueError, match="rate"):
        substeps_for(0.0)


def test_robots_drive_and_turn_close_to_the_kinematic_unicycle() -> None:
    s = scenario(THREE, FAR_TARGET)
    commands = [(0.26, 0.0), (0.1, 1.0), (0.15, -0.8)]
    kinematic = [Pose(*r.pose) for r in s.robots]
    with PhysicsWorld(s) as world:
        assert np.allclose(world.poses(), [r.pose for r in s.robots], atol=1e-6)
        speeds = []
        for _ in range(150):  # 3 s
            before = world.poses()
            for k, (v, w) in enumerate(commands):
                world.command(k, v, w)
                kinematic[k] = integrate(kinematic[k], *s.robots[k].spec.executed(v, w), 0.02)
            world.step_frame()
            speeds.append(float(np.hypot(*(world.poses()[0, :2] - before[0, :2]))) / 0.02)
        poses = world.poses()
        assert world.time == pytest.approx(3.0)
        assert not world.contacts.points
    # It accelerates (not at once) and then runs at the commanded 0.26 m/s.
    assert speeds[0] < 0.15
    assert np.mean(speeds[25:]) == pytest.approx(0.26, abs=0.003)
    for k, p in enumerate(poses):
        ref = kinematic[k]
        # the acceleration transient: about 0.05 s of lag, ~1 cm and w * 0.05 s (0.04 rad)
        assert math.hypot(p[0] - ref.x, p[1] - ref.y) < 0.03, (k, p, ref)
        dyaw = math.remainder(p[2] - ref.theta, 2 * math.pi)
        assert abs(dyaw) < 0.05, (k, p, ref)


def test_two_robots_pushed_together_make_an_engine_contact() -> None:
    robots = """
[[robots]]
id = "r1"
pose = [-0.4, 0.0, 0.0]
[[robots]]
id = "r2"
pose = [0.4, 0.0, 3.141592653589793]
[[robots]]
id = "r3"
pose = [0.0, -3.0, 0.0]
"""
    with PhysicsWorld(scenario(robots, FAR_TARGET)) as world:
        assert not world.contacts.points  # 0.8 m apart: clear
        kinds: set[str] = set()
        for _ in range(100):
            world.command(0, 0.2, 0.0)
            world.command(1, 0.2, 0.0)
            world.step_frame()
            kinds |= {c.kind for c in world.contacts.points}
            if world.contacts.physical:
                pair = {world.contacts.points[0].a, world.contacts.points[0].b}
                assert pair == {"r1", "r2"}
                xy = world.contacts.xy()
                assert np.all(np.abs(xy[:, 0]) < 0.1)  # where their fronts meet, near x = 0
                break
        assert kinds == {"robot-robot"}


def test_a_dynamic_target_is_pushed_a_kinematic_one_is_not() -> None:
    robots = """
[[robots]]
id = "r1"
pose = [-0.6, 0.0, 0.0]
[[robots]]
id = "r2"
pose = [-0.6, 2.0, 0.0]
[[robots]]
id = "r3"
pose = [0.0, -3.0, 0.0]
"""
    targets = """
[[targets]]
id = "t1"
path = [[0.0, 0.0, 0.0]]
physics = "dynamic"
[[targets]]
id = "t2"
path = [[0.0, 0.0, 2.0]]
"""
    with PhysicsWorld(scenario(robots, targets)) as world:
        touched = 0
        for _ in range(150):  # both robots drive into their target for 3 s
            world.command(0, 0.26, 0.0)
            world.command(1, 0.26, 0.0)
            world.step_frame()
            touched += world.contacts.physical
        xy = world.target_positions()
        assert touched > 0
        assert xy[0, 0] > 0.05  # t1 was pushed along +x, off its standing point
        assert tuple(xy[1]) == (0.0, 2.0)  # t2 stays on its path: it pushes, not pushed
        assert world.poses()[1, 0] < -0.6 + 0.3  # so r2 stalls in front of it


def test_walls_and_obstacles_are_bodies() -> None:
    robots = """
[[robots]]
id = "r1"
pose = [1.5, 0.0, 0.0]
[[robots]]
id = "r2"
pose = [-1.0, 0.0, 3.141592653589793]
[[robots]]
id = "r3"
pose = [0.0, -1.0, 0.0]
"""
    extra = (
        "[arena]\nx = [-2.0, 2.0]\ny = [-1.6, 1.6]\n"
        '[[obstacles]]\nid = "p"\ncenter = [-1.6, 0.0]\nradius = 0.1\n'
    )
    with PhysicsWorld(scenario(robots, FAR_TARGET.replace("6.0, 6.0", "0.0, 1.0"), extra)) as w:
        kinds: set[str] = set()
        for _ in range(150):
            w.command(0, 0.2, 0.0)  # into the wall at x = 2
            w.command(1, 0.2, 0.0)  # into the pillar at x = -1.6
            w.step_frame()
            kinds |= {c.kind for c in w.contacts.points}
        assert kinds == {"robot-wall", "robot-obstacle"}
        assert w.poses()[0, 0] < 2.0 - 0.05  # the wall holds it


def test_the_live_world_runs_the_lockstep_worlds_physics_in_other_steps() -> None:
    from sim.physics import PybulletEngine
    from sim.world import SimWorld

    s = scenario(THREE, FAR_TARGET)
    commands = [(0.26, 0.0), (0.1, 1.0), (0.15, -0.8)]
    with PhysicsWorld(s) as lockstep:
        engine = PybulletEngine(s)  # fleet-sim's: not lockstep
        live = SimWorld(engine, {r.id: r.spec for r in s.robots})
        try:
            for _ in range(50):
                for k, (v, w) in enumerate(commands):
                    lockstep.command(k, v, w)
                    live.command(s.robots[k].id, v, w)
                lockstep.step_frame()
                for _ in range(4):  # fleet-sim's 4 substeps of 5 ms a frame
                    live.step(0.005)
            assert engine.physics.time == pytest.approx(1.0)  # 250 engine steps, not 200
            got = np.array([[b.x, b.y, b.yaw] for b in live.bodies()[:3]])
            assert np.allclose(got, lockstep.poses(), atol=2e-3)
            assert live.bodies()[3].id == "t1"
        finally:
            live.close()


def test_a_standing_robot_holds_its_wheels() -> None:
    with PhysicsWorld(scenario(THREE, FAR_TARGET)) as world:
        start = world.poses()
        for _ in range(150):  # 3 s, never commanded
            world.step_frame()
        drift = np.hypot(*(world.poses()[:, :2] - start[:, :2]).T)
    # a bare zero-speed wheel motor let the Burger roll 5 mm in 3 s; held, what is left is the
    # solver's slide at 10 iterations (docs/physics.md), 1-3 mm depending on the heading
    assert drift.max() < 0.004


def test_a_turtlebot3_target_drives_its_path_heading_along_it_and_pushes() -> None:
    robots = """
[[robots]]
id = "r1"
pose = [0.8, 0.0, 1.5707963267948966]
[[robots]]
id = "r2"
pose = [0.0, 3.0, 0.0]
[[robots]]
id = "r3"
pose = [0.0, -3.0, 0.0]
"""
    targets = """
[[targets]]
id = "t1"
path = [[0.0, 0.0, 0.0], [10.0, 2.0, 0.0]]
body = "waffle_pi"
"""
    with PhysicsWorld(scenario(robots, targets)) as world:
        kinds: set[str] = set()
        for _ in range(200):  # 4 s: the target drives 0.8 m along +x into r1, which stands
            world.step_frame()
            kinds |= {c.kind for c in world.contacts.points}
        assert kinds == {"robot-target"}
        assert tuple(world.target_positions()[0]) == pytest.approx((0.8, 0.0))
        assert world.poses()[0, 0] > 0.8 + 0.1  # r1 was pushed ahead of it


def test_a_turtlebot3_target_cannot_be_dynamic() -> None:
    from fleet.config.loader import ConfigError

    targets = (
        '[[targets]]\nid = "t1"\npath = [[0.0, 0.0, 0.0]]\nbody = "burger"\nphysics = "dynamic"\n'
    )
    with pytest.raises(ConfigError, match=r"targets\[0\]\.physics: a burger target is kinematic"):
        scenario(THREE, targets)

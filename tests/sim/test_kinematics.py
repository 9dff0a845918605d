"""SimWorld: zero-order hold, clamping, the command timeout, targets on their paths."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fleet.config.loader import decode_scenario, load_scenario
from fleet.config.paths import frame_count, target_positions
from fleet.config.schema import Scenario
from fleet.control.robots import BURGER, MODELS, WAFFLE, WAFFLE_PI
from fleet.control.unicycle import Pose, integrate
from lab.eval.evaluate import evaluate
from sim.world import Held, SimWorld, applied_command

SCENARIO = """
name = "kin"
duration = 4.0
rate = 8.0

[control]
d = 1.0
v_max = 0.26
w_max = 1.82

[[robots]]
id = "r1"
pose = [2.0, 0.0, 1.5707963267948966]
[[robots]]
id = "r2"
pose = [-1.0, 1.5, 0.3]
[[robots]]
id = "r3"
pose = [-1.0, -1.5, -2.0]

[[targets]]
id = "t1"
path = [[0.0, 0.0, 0.0], [2.0, 1.0, 0.0], [4.0, 1.0, 1.0]]
[[targets]]
id = "t2"
path = [[1.0, 0.5, 0.5]]
"""

ROOT = Path(__file__).resolve().parents[2]
DT = 0.125  # s: a power of two, so that sim times add up exactly


@pytest.fixture
def scenario() -> Scenario:
    return decode_scenario(SCENARIO, "kin.toml")


def _world(scenario: Scenario, cmd_timeout: float = 10.0) -> SimWorld:
    return SimWorld.from_scenario(scenario, cmd_timeout)


def _close(a: Pose, b: Pose, tol: float = 1e-12) -> bool:
    dtheta = math.atan2(math.sin(a.theta - b.theta), math.cos(a.theta - b.theta))
    return abs(a.x - b.x) <= tol and abs(a.y - b.y) <= tol and abs(dtheta) <= tol


def test_held_command_integrates_exactly_like_unicycle_integrate(scenario: Scenario) -> None:
    world = _world(scenario)
    start = world.pose("r1")
    assert world.command("r1", 0.2, 0.7)
    chained = start
    for n in range(1, 9):
        world.step(DT)
        # one arc from where the command began, to the last bit: n steps are one long one
        assert world.pose("r1") == integrate(start, 0.2, 0.7, n * DT)
        chained = integrate(chained, 0.2, 0.7, DT)
    # the same arc as step by step, up to the rounding of each step's pose
    assert _close(world.pose("r1"), chained)
    assert world.pose("r1") != chained  # the premise: the rounding shows, so one arc it is
    assert world.time == 8 * DT


def test_newest_command_replaces_the_held_one(scenario: Scenario) -> None:
    world = _world(scenario)
    world.command("r1", 0.2, 0.0)
    world.step(DT)
    after_first = world.pose("r1")
    world.command("r1", -0.1, 1.0)
    world.step(DT)
    assert world.pose("r1") == integrate(after_first, -0.1, 1.0, DT)


def test_commands_beyond_the_limits_are_clamped(scenario: Scenario) -> None:
    world = _world(scenario)
    start = world.pose("r2")
    world.command("r2", 5.0, -9.0)
    world.step(DT)
    assert world.pose("r2") == integrate(start, 0.26, -1.82, DT)
    assert applied_command(Held(-1.0, 3.0, 0.0), 0.0, WAFFLE_PI, 1.0) == (-0.26, 1.82)
    assert applied_command(Held(0.1, -0.2, 0.0), 0.0, WAFFLE_PI, 1.0) == (0.1, -0.2)


@pytest.mark.parametrize(
    ("v", "w", "executed"),
    [
        (0.009, -0.009, (0.0, 0.0)),  # below one count: nothing
        (0.1234, -0.5678, (0.12, -0.56)),  # toward zero, not to nearest
        (-0.019, 0.999, (-0.01, 0.99)),
        (0.29, 1.0, (0.26, 1.0)),  # 0.29 * 100 is 28.999..., then the limit
    ],
)
def test_the_base_truncates_commands_to_hundredths_toward_zero(
    v: float, w: float, executed: tuple[float, float]
) -> None:
    assert WAFFLE_PI.executed(v, w) == pytest.approx(executed, abs=1e-15)
    assert applied_command(Held(v, w, 0.0), 0.0, WAFFLE_PI, 1.0) == WAFFLE_PI.executed(v, w)


def test_each_model_has_its_turtlebot3_limits() -> None:
    assert BURGER.executed(1.0, -9.0) == (0.22, -2.84)
    assert WAFFLE.executed(1.0, -9.0) == (0.26, -1.82)
    assert WAFFLE_PI.executed(-1.0, 9.0) == (-0.26, 1.82)
    assert sorted(MODELS) == ["burger", "waffle", "waffle_pi"]


def test_the_sim_runs_each_robot_under_its_own_model(scenario: Scenario) -> None:
    burger = decode_scenario(
        SCENARIO.replace('id = "r2"', 'id = "r2"\nmodel = "burger"'), "kin.toml"
    )
    assert [r.model for r in burger.robots] == ["waffle_pi", "burger", "waffle_pi"]
    world = _world(burger)
    start = {r: world.pose(r) for r in world.robot_ids}
    for robot in world.robot_ids:
        world.command(robot, 0.255, 2.5)
    world.step(DT)
    assert world.pose("r1") == integrate(start["r1"], 0.25, 1.82, DT)
    assert world.pose("r2") == integrate(start["r2"], 0.22, 2.5, DT)


def test_a_command_older_than_the_timeout_stops_the_robot(scenario: Scenario) -> None:
    world = _world(scenario, cmd_timeout=0.5)
    start = world.pose("r1")
    world.command("r1", 0.2, 0.5)
    for _ in range(16):  # 2 s
        world.step(DT)
    # held during the steps that start at 0, 0.125, ..., 0.5 (age <= timeout), then stopped
    assert _close(world.pose("r1"), integrate(start, 0.2, 0.5, 5 * DT))
    assert world.timeouts == 1
    assert world.held("r1") is None
    assert applied_command(Held(0.2, 0.5, 0.0), 0.5 + 1e-9, WAFFLE_PI, 0.5) == (0.0, 0.0)


def test_a_fresh_command_after_a_timeout_moves_the_robot_again(scenario: Scenario) -> None:
    world = _world(scenario, cmd_timeout=0.25)
    world.command("r1", 0.2, 0.0)
    for _ in range(8):
        world.step(DT)
    stopped = world.pose("r1")
    world.command("r1", 0.1, 0.0)
    world.step(DT)
    assert world.pose("r1") == integrate(stopped, 0.1, 0.0, DT)


def test_robots_without_a_command_stand_still(scenario: Scenario) -> None:
    world = _world(scenario)
    before = {r: world.pose(r) for r in world.robot_ids}
    world.command("r1", 0.2, 0.3)
    for _ in range(20):
        world.step(DT)
    assert world.pose("r2") == before["r2"]
    assert world.pose("r3") == before["r3"]
    assert world.pose("r1") != before["r1"]
    assert world.timeouts == 0


def test_commands_for_unknown_robots_are_ignored(scenario: Scenario) -> None:
    world = _world(scenario)
    before = [world.pose(r) for r in world.robot_ids]
    assert not world.command("r9", 0.2, 0.3)
    world.step(DT)
    assert [world.pose(r) for r in world.robot_ids] == before


@pytest.mark.parametrize("t", [0.0, 0.5, 1.0, 1.7, 2.0, 3.25, 4.0, 9.0])
def test_targets_follow_their_paths(scenario: Scenario, t: float) -> None:
    world = _world(scenario)
    targets = [b for b in world.bodies(t) if b.kind == "target"]
    expected = target_positions(scenario, t)
    assert [b.id for b in targets] == ["t1", "t2"]
    assert np.allclose([(b.x, b.y) for b in targets], expected, rtol=0.0, atol=1e-12)
    assert all(b.yaw == 0.0 and b.valid for b in targets)


def test_bodies_are_robots_in_scenario_order_then_targets(scenario: Scenario) -> None:
    world = _world(scenario)
    world.command("r3", 0.1, 0.1)
    world.step(DT)
    bodies = world.bodies()
    assert [(b.id, b.kind) for b in bodies] == [
        ("r1", "robot"),
        ("r2", "robot"),
        ("r3", "robot"),
        ("t1", "target"),
        ("t2", "target"),
    ]
    r3 = world.pose("r3")
    assert (bodies[2].x, bodies[2].y, bodies[2].yaw) == (r3.x, r3.y, r3.theta)
    assert bodies[3].x == pytest.approx(target_positions(scenario, DT)[0][0])


def test_same_commands_at_the_same_times_give_the_same_world(scenario: Scenario) -> None:
    def run() -> list[Pose]:
        world = _world(scenario, cmd_timeout=0.3)
        for k in range(40):
            if k % 7 == 0:
                world.command("r1", 0.01 * k, 0.9 - 0.05 * k)
                world.command("r2", -0.2, 0.02 * k)
            world.step(DT / 4)
        return [world.pose(r) for r in world.robot_ids]

    assert run() == run()


@pytest.mark.parametrize("dt", [0.0, -0.1, math.nan, math.inf])
def test_step_rejects_a_bad_dt(scenario: Scenario, dt: float) -> None:
    with pytest.raises(ValueError, match="dt"):
        _world(scenario).step(dt)


def test_world_rejects_a_bad_timeout(scenario: Scenario) -> None:
    with pytest.raises(ValueError, match="cmd_timeout"):
        SimWorld.from_scenario(scenario, 0.0)


def test_replaying_the_lockstep_commands_reproduces_the_lockstep_run() -> None:
    """The sim's kinematics are the lockstep evaluator's: same commands, same poses, to the
    last bit, though the sim takes 4 steps per frame (a live run is then the lockstep run
    whenever every command arrives in time)."""
    scenario = load_scenario(ROOT / "deploy" / "scenarios" / "paper-test1.toml", ["duration=4"])
    trace = evaluate(scenario).trace
    world = SimWorld.from_scenario(scenario, cmd_timeout=0.1)
    substeps = 4
    for k in range(frame_count(scenario)):
        poses = np.array([world.pose(r) for r in world.robot_ids])
        assert np.array_equal(poses, trace.robots[k]), k
        for robot, (v, w) in zip(world.robot_ids, trace.commands[k], strict=True):
            world.command(robot, float(v), float(w))
        for _ in range(substeps):
            world.step(1.0 / (scenario.rate * substeps))

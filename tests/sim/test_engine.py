"""The one engine interface: every engine opened by name, the held-command rules once in
SimWorld over any engine, and the lockstep evaluator moving its robots only through it."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from fleet.config.loader import decode_scenario, load_scenario
from fleet.config.paths import target_positions
from fleet.config.schema import Scenario
from fleet.control.robots import WAFFLE_PI
from fleet.control.unicycle import Pose, integrate
from lab.eval.evaluate import evaluate
from sim.engine import ENGINES, Drive, Engine, NoneEngine
from sim.kinematics import KinematicEngine
from sim.world import SimWorld, open_engine

SCENARIO = """
name = "engines"
duration = 2.0
rate = 8.0

[control]
d = 1.0

[[robots]]
id = "r1"
pose = [2.0, 0.0, 4.0]
[[robots]]
id = "r2"
pose = [-1.0, 1.5, 0.3]
[[robots]]
id = "r3"
pose = [-1.0, -1.5, -2.0]

[[targets]]
id = "t1"
path = [[0.0, 0.0, 0.0], [2.0, 1.0, 0.0]]
"""
DT = 0.125  # s, one frame
ROOT = Path(__file__).resolve().parents[2]
HAS_PYBULLET = importlib.util.find_spec("pybullet") is not None


@pytest.fixture
def scenario() -> Scenario:
    return decode_scenario(SCENARIO, "engines.toml")


@pytest.mark.parametrize("name", ENGINES)
def test_every_engine_opens_by_name_with_the_bodies_by_id_at_t0(
    scenario: Scenario, name: str
) -> None:
    if name == "pybullet" and not HAS_PYBULLET:
        pytest.importorskip("pybullet")
    engine: Engine = open_engine(name, scenario)
    try:
        assert engine.name == name
        assert engine.robot_ids == ("r1", "r2", "r3")
        truth = engine.truth()
        assert truth.time == engine.time == 0.0
        assert dict(truth.robots) == {r.id: Pose(*r.pose) for r in scenario.robots}
        assert (truth.contacts is not None) == engine.collides == (name == "pybullet")
        later = engine.truth(1.5)
        assert later.targets == {"t1": tuple(target_positions(scenario, 1.5)[0])}
        assert [(b.id, b.kind) for b in later.bodies()][-1] == ("t1", "target")
    finally:
        engine.close()


def test_an_unknown_engine_is_refused_naming_the_engines(scenario: Scenario) -> None:
    with pytest.raises(ValueError, match=r"engine must be one of .*'none'.*got 'ode'"):
        open_engine("ode", scenario)


def test_the_world_hands_the_engine_each_robots_executed_command_and_its_start(
    scenario: Scenario,
) -> None:
    """The hold rules live in SimWorld, whatever the engine: the base's executed command, the
    time the robot began to run it (a heartbeat keeps it), nothing once it timed out."""
    engine = NoneEngine.from_scenario(scenario)
    world = SimWorld(engine, {r.id: r.spec for r in scenario.robots}, cmd_timeout=0.3)
    world.command("r1", 0.555, -9.0)
    world.step(DT)
    assert engine.last == {"r1": Drive(*WAFFLE_PI.executed(0.555, -9.0), since=0.0)}
    assert world.refresh("r1")  # a heartbeat at 0.125: the same run
    world.command("r2", 0.1, 0.0)
    world.step(DT)
    assert engine.last == {"r1": Drive(0.26, -1.82, 0.0), "r2": Drive(0.1, 0.0, DT)}
    for _ in range(4):  # past the 0.3 s timeout of both
        world.step(DT)
    assert engine.last == {}
    assert world.timeouts == 2
    assert world.pose("r1") == Pose(*scenario.robots[0].pose)  # the none engine moves nothing


def test_a_held_zero_is_integrated_as_the_lockstep_evaluator_integrates_it(
    scenario: Scenario,
) -> None:
    """A zero command is a run too (the evaluator always integrated it: the heading comes back
    wrapped, 4.0 rad -> 4.0 - 2 pi); a robot that holds nothing stands exactly still."""
    world = SimWorld(
        KinematicEngine.from_scenario(scenario), {r.id: r.spec for r in scenario.robots}
    )
    start = world.pose("r1")
    world.command("r1", 0.0, 0.0)
    world.step(DT)
    assert world.pose("r1") == integrate(start, 0.0, 0.0, DT)
    assert world.pose("r1").theta == pytest.approx(4.0 - 2 * np.pi, abs=1e-15)
    assert world.pose("r2") == Pose(*scenario.robots[1].pose)


def test_the_evaluator_moves_its_robots_only_through_the_engine() -> None:
    """``fleet eval`` has no integration of its own: in the ``none`` engine its robots stay at
    their start poses in every frame, though the agents command them to move."""
    s = load_scenario(ROOT / "deploy" / "scenarios" / "paper-test5.toml", ["duration=1"])
    trace = evaluate(s, engine="none").trace
    start = np.array([r.pose for r in s.robots])
    assert np.abs(trace.commands[:, :, 0]).max() > 0.01  # the premise: they were told to move
    assert all(np.array_equal(frame, start) for frame in trace.robots)


def test_a_lockstep_pybullet_engine_steps_only_whole_frames(scenario: Scenario) -> None:
    pytest.importorskip("pybullet")
    engine = open_engine("pybullet", scenario, lockstep=True)
    try:
        with pytest.raises(ValueError, match="lockstep pybullet engine steps 1/rate"):
            engine.step({}, DT / 4)
        truth = engine.step({"r2": Drive(0.2, 0.0, 0.0)}, DT)
        assert truth.time == DT
        assert truth.robots["r2"].x > -1.0  # it drove
        assert truth.contacts is not None
        assert not truth.contacts.points
    finally:
        engine.close()

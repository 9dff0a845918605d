"""Deterministic lockstep evaluation of a scenario in one process.

Each frame: targets move along their paths, every agent runs the same step the robot-agent process
runs, then every robot's base turns the command into what it runs (its model's 0.01 resolution and
limits, :meth:`~fleet.control.robots.RobotModel.executed`, as the simulator does), holds it for one
frame period, and is integrated exactly with the unicycle kinematics the simulator uses. Same file,
same numbers.

A scenario's ``[[dropouts]]`` take robots out of the active set for a while: such a robot's
command is zero (its guard's), its PID starts over (its agent's "inactive"), its body stays as
an obstacle, and the others' steps take the active mask (the bridge's ``Frame.active``) and
re-form without it. The metrics of those frames are taken against the active set's reference,
and each change of the set is reported (:class:`~lab.eval.metrics.Reformation`): the largest
jump of a goal, measured on the frame of the change as the goal under the new set minus the
goal under the old one, the time to re-form, and the contacts until the next change.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray

from fleet.config.bind import robot_params
from fleet.config.paths import TargetPaths, frame_count, frame_times, robot_poses
from fleet.config.schema import Scenario
from fleet.control.agent import AgentStep, StepResult, first_frame_slots, robot_step
from fleet.control.formation import reference_positions
from fleet.control.occlusion import LastSeen
from fleet.control.pid import PidState, PidTerms
from fleet.control.standoff import Progress
from fleet.control.target_speed import TargetSpeeds
from fleet.control.unicycle import Pose, integrate
from lab.eval.metrics import (
    Change,
    FrameMeter,
    FrameMetrics,
    Report,
    RunRecord,
    record_run,
    reformations,
    summarize,
)
from lab.eval.trace import Trace

FloatArray = NDArray[np.float64]


class Evaluation(NamedTuple):
    report: Report
    trace: Trace
    record: RunRecord


FrameHook = Callable[[int, float, FrameMetrics], None]
Engine = Literal["kinematic", "pybullet"]
ENGINES: tuple[Engine, ...] = ("kinematic", "pybullet")
Mask = tuple[bool, ...] | None

_STILL = PidTerms((0.0, 0.0), (0.0, 0.0), (0.0, 0.0))


def idle_result(pose: list[float]) -> StepResult:
    """What an inactive robot's agent reports in the trace: zero, its goal where it stands."""
    here = (pose[0], pose[1])
    return StepResult(0.0, 0.0, (0.0, 0.0), (0.0, 0.0), 0.0, here, here, here, 0.0, _STILL)


def goal_jump(
    agents: list[AgentStep],
    states: list[PidState],
    t: float,
    robots: list[list[float]],
    targets: list[list[float]],
    before: Mask,
    after: Mask,
) -> float:
    """The largest distance (m) between a robot's goal under ``before`` and under ``after``,
    on the same frame, over the robots active in both (0 when none is)."""
    n = len(agents)
    old = before if before is not None else (True,) * n
    new = after if after is not None else (True,) * n
    jump = 0.0
    for i, agent in enumerate(agents):
        if old[i] and new[i]:
            a = agent(states[i], t, robots, targets, None, before)[0].desired
            b = agent(states[i], t, robots, targets, None, after)[0].desired
            jump = max(jump, float(np.hypot(b[0] - a[0], b[1] - a[1])))
    return jump


def evaluate(
    scenario: Scenario, on_frame: FrameHook | None = None, engine: Engine = "kinematic"
) -> Evaluation:
    """Run ``scenario`` in lockstep and measure it; ``on_frame(k, t, metrics)`` after each
    frame is measured (progress lines).

    ``engine = "pybullet"`` runs the same agents' steps in the physics world
    (:class:`sim.physics.PhysicsWorld`) instead of the exact unicycle: the robots' poses and
    the dynamic targets' positions are the engine's at each frame, and the report counts the
    frames with an engine contact (``physical_contacts``: robot-robot or robot-target;
    ``physical_scene_contacts``: robot-wall or robot-obstacle)."""
    per_robot = robot_params(scenario)  # bound once; only the speed limits differ by robot
    params = per_robot[0]
    n_r = len(scenario.robots)
    steps = frame_count(scenario)
    dt = 1.0 / scenario.rate
    bases = [r.spec for r in scenario.robots]
    radii = [base.body_radius for base in bases]
    paths = TargetPaths.of(scenario)
    poses = robot_poses(scenario).copy()
    times = frame_times(scenario)
    slots = first_frame_slots(params.order, poses.tolist(), paths.at(float(times[0])).tolist())
    agents = [robot_step(per_robot[k], radii, k, slots) for k in range(n_r)]
    states = [PidState() for _ in range(n_r)]
    # Each agent's stand-off state (fleet.control.standoff), carried as the agent carries it.
    progress: list[Progress | None] = [None] * n_r
    # The agents' memory of where each robot was last seen (fleet.control.occlusion): every
    # frame here has every robot, so it gives no ghost, but it is the robot-agent's path.
    last_seen = LastSeen([p.v_max for p in per_robot], radii)
    reference = reference_positions(n_r, params.d0)
    safety = scenario.safety
    # Each target's speed bound for the filters, from its last frames, as every agent's.
    target_speeds = TargetSpeeds(safety.target_speed_max)
    meter = FrameMeter(
        reference if slots is None else reference[list(slots)],
        params.d,
        d0=params.d0,
        slots=slots,
        body_radii=np.asarray(radii),
        target_radius=safety.target_radius,
        arena=None if scenario.arena is None else scenario.arena.bounds,
        obstacles=tuple((o.center[0], o.center[1], o.radius) for o in scenario.obstacles),
    )
    target_radii = np.array(
        [t.radius if t.radius is not None else safety.target_radius for t in scenario.targets]
    )
    radius_column = target_radii.tolist()

    world = None
    if engine == "pybullet":
        from sim.physics import PhysicsWorld  # the physics engine only when asked for

        world = PhysicsWorld(scenario)
    elif engine != "kinematic":
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    physical = np.zeros(steps, dtype=bool)
    scene = np.zeros(steps, dtype=bool)
    contact_points: list[FloatArray] = []

    robots_log = np.empty((steps, n_r, 3))
    targets_log = np.empty((steps, len(scenario.targets), 2))
    commands = np.empty((steps, n_r, 2))
    active = np.zeros((steps, n_r), dtype=bool)
    infeasible = np.zeros((steps, n_r), dtype=bool)
    slack = np.zeros((steps, n_r))
    goal_distance = np.full((steps, n_r), np.nan)  # m, each agent's |u_i|: NaN when out
    in_set = np.ones((steps, n_r), dtype=bool) if scenario.dropouts else None
    internals: list[list[StepResult]] = []
    frames: list[FrameMetrics] = []
    changes: list[Change] = []
    previous: Mask = None
    for k in range(steps):
        t = float(times[k])
        if world is None:
            targets = paths.at(t)
        else:  # the contacts of the physics steps that led to this frame
            targets = world.target_positions()
            physical[k], scene[k] = world.contacts.physical, world.contacts.scene
            contact_points.append(world.contacts.xy())
        robots_log[k] = poses
        targets_log[k] = targets
        mask = scenario.active_at(t)
        if in_set is not None and mask is not None:
            in_set[k] = mask
        frames.append(meter(poses, targets, target_radii, mask))
        if on_frame is not None:
            on_frame(k, t, frames[-1])
        # The step takes Python rows: one conversion per frame, shared by every agent.
        pose_rows = poses.tolist()
        target_rows = [[x, y, r] for (x, y), r in zip(targets.tolist(), radius_column, strict=True)]
        if mask != previous:
            jump = goal_jump(agents, states, t, pose_rows, target_rows, previous, mask)
            changes.append(Change(k, mask if mask is not None else (True,) * n_r, jump))
            previous = mask
        ghosts = last_seen.update(t, pose_rows, None)
        speeds = target_speeds.update(t, target_rows)
        results = []
        for i, agent in enumerate(agents):
            if mask is not None and not mask[i]:  # out: zero, and a fresh PID when back
                result, states[i] = idle_result(pose_rows[i]), PidState()
                progress[i] = None
            else:
                result, states[i] = agent(
                    states[i], t, pose_rows, target_rows, None, mask, ghosts, speeds, progress[i]
                )
                progress[i] = result.progress
                goal_distance[k, i] = math.hypot(*result.u)
            results.append(result)
            commands[k, i] = (result.v, result.w)
            active[k, i] = result.safety_active
            infeasible[k, i] = result.safety_infeasible
            slack[k, i] = result.safety_slack
        internals.append(results)
        if world is not None:
            for i, (v, w) in enumerate(commands[k].tolist()):
                world.command(i, v, w)  # the base's executed command, as below
            world.step_frame()
            poses = world.poses()
            continue
        poses = np.array(
            [
                integrate(Pose(*pose_rows[i]), *bases[i].executed(float(v), float(w)), dt)
                for i, (v, w) in enumerate(commands[k])
            ]
        )
    if world is not None:
        world.close()
    record = record_run(
        frames,
        commands,
        scenario.rate,
        active,
        infeasible,
        slack,
        robots_log[..., :2],
        goal_distance,
    )
    report = summarize(
        record,
        scenario=scenario.name,
        method=params.method,
        robot_ids=[r.id for r in scenario.robots],
        n_t=len(scenario.targets),
        d=params.d,
        duration=scenario.duration,
        gains=dataclasses.asdict(params.gains),
        order=params.order,
        safety=params.safety is not None,
        reformation=reformations(changes, record, [r.id for r in scenario.robots]),
        engine=engine,
        physical_contacts=None if world is None else int(physical.sum()),
        physical_scene_contacts=None if world is None else int(scene.sum()),
    )
    trace = Trace(
        times,
        robots_log,
        targets_log,
        commands,
        internals,
        frames,
        contacts=None if world is None else contact_points,
        active=in_set,
    )
    return Evaluation(report, trace, record)

"""Deterministic lockstep evaluation of a scenario in one process.

Each frame: targets move along their paths, every agent runs the same step the robot-agent process
runs, then every robot's base turns the command into what it runs (its model's 0.01 resolution and
limits, :meth:`~fleet.control.robots.RobotModel.executed`, as the simulator does), holds it for one
frame period, and is integrated exactly with the unicycle kinematics the simulator uses. Same file,
same numbers.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from fleet.config.paths import TargetPaths, frame_count, frame_times, robot_poses
from fleet.config.schema import Scenario
from fleet.control.agent import StepResult, first_frame_slots, robot_step
from fleet.control.formation import reference_positions
from fleet.control.params import control_params
from fleet.control.pid import PidState
from fleet.control.unicycle import Pose, integrate
from fleet.eval.metrics import FrameMeter, FrameMetrics, Report, RunRecord, record_run, summarize
from fleet.eval.trace import Trace

FloatArray = NDArray[np.float64]


class Evaluation(NamedTuple):
    report: Report
    trace: Trace
    record: RunRecord


FrameHook = Callable[[int, float, FrameMetrics], None]


def evaluate(scenario: Scenario, on_frame: FrameHook | None = None) -> Evaluation:
    """Run ``scenario`` in lockstep and measure it; ``on_frame(k, t, metrics)`` after each
    frame is measured (progress lines)."""
    params = control_params(scenario.control, room=scenario)
    n_r = len(scenario.robots)
    steps = frame_count(scenario)
    dt = 1.0 / scenario.rate
    bases = [r.spec for r in scenario.robots]
    radii = [base.body_radius for base in bases]
    paths = TargetPaths.of(scenario)
    poses = robot_poses(scenario).copy()
    times = frame_times(scenario)
    slots = first_frame_slots(params.order, poses.tolist(), paths.at(float(times[0])).tolist())
    agents = [robot_step(scenario, k, slots) for k in range(n_r)]
    states = [PidState() for _ in range(n_r)]
    reference = reference_positions(n_r, params.d0)
    safety = scenario.safety
    meter = FrameMeter(
        reference if slots is None else reference[list(slots)],
        params.d,
        body_radii=np.asarray(radii),
        target_radius=safety.target_radius,
        arena=None if scenario.arena is None else scenario.arena.bounds,
        obstacles=tuple((o.center[0], o.center[1], o.radius) for o in scenario.obstacles),
    )
    target_radii = np.array(
        [t.radius if t.radius is not None else safety.target_radius for t in scenario.targets]
    )
    radius_column = target_radii.tolist()

    robots_log = np.empty((steps, n_r, 3))
    targets_log = np.empty((steps, len(scenario.targets), 2))
    commands = np.empty((steps, n_r, 2))
    active = np.zeros((steps, n_r), dtype=bool)
    infeasible = np.zeros((steps, n_r), dtype=bool)
    internals: list[list[StepResult]] = []
    frames: list[FrameMetrics] = []
    for k in range(steps):
        t = float(times[k])
        targets = paths.at(t)
        robots_log[k] = poses
        targets_log[k] = targets
        frames.append(meter(poses, targets, target_radii))
        if on_frame is not None:
            on_frame(k, t, frames[-1])
        # The step takes Python rows: one conversion per frame, shared by every agent.
        pose_rows = poses.tolist()
        target_rows = [[x, y, r] for (x, y), r in zip(targets.tolist(), radius_column, strict=True)]
        results = []
        for i, agent in enumerate(agents):
            result, states[i] = agent(states[i], t, pose_rows, target_rows)
            results.append(result)
            commands[k, i] = (result.v, result.w)
            active[k, i] = result.safety_active
            infeasible[k, i] = result.safety_infeasible
        internals.append(results)
        poses = np.array(
            [
                integrate(Pose(*pose_rows[i]), *bases[i].executed(float(v), float(w)), dt)
                for i, (v, w) in enumerate(commands[k])
            ]
        )
    record = record_run(frames, commands, scenario.rate, active, infeasible)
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
    )
    trace = Trace(times, robots_log, targets_log, commands, internals, frames)
    return Evaluation(report, trace, record)

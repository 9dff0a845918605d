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
from fleet.control.agent import StepResult, make_agent_step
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
    params = control_params(scenario.control)
    n_r = len(scenario.robots)
    steps = frame_count(scenario)
    dt = 1.0 / scenario.rate
    bases = [r.spec for r in scenario.robots]
    agents = [
        make_agent_step(control_params(scenario.control, base), n_r, k)
        for k, base in enumerate(bases)
    ]
    states = [PidState() for _ in range(n_r)]
    meter = FrameMeter(reference_positions(n_r, params.d0), params.d)
    paths = TargetPaths.of(scenario)

    poses = robot_poses(scenario).copy()
    times = frame_times(scenario)
    robots_log = np.empty((steps, n_r, 3))
    targets_log = np.empty((steps, len(scenario.targets), 2))
    commands = np.empty((steps, n_r, 2))
    internals: list[list[StepResult]] = []
    frames: list[FrameMetrics] = []
    for k in range(steps):
        t = float(times[k])
        targets = paths.at(t)
        robots_log[k] = poses
        targets_log[k] = targets
        frames.append(meter(poses, targets))
        if on_frame is not None:
            on_frame(k, t, frames[-1])
        # The step takes Python rows: one conversion per frame, shared by every agent.
        pose_rows, target_rows = poses.tolist(), targets.tolist()
        results = []
        for i, agent in enumerate(agents):
            result, states[i] = agent(states[i], t, pose_rows, target_rows)
            results.append(result)
            commands[k, i] = (result.v, result.w)
        internals.append(results)
        poses = np.array(
            [
                integrate(Pose(*pose_rows[i]), *bases[i].executed(float(v), float(w)), dt)
                for i, (v, w) in enumerate(commands[k])
            ]
        )
    record = record_run(frames, commands, scenario.rate)
    report = summarize(
        record,
        scenario=scenario.name,
        method=params.method,
        robot_ids=[r.id for r in scenario.robots],
        n_t=len(scenario.targets),
        d=params.d,
        duration=scenario.duration,
        gains=dataclasses.asdict(params.gains),
    )
    trace = Trace(times, robots_log, targets_log, commands, internals, frames)
    return Evaluation(report, trace, record)

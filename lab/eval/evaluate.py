"""Deterministic lockstep evaluation of a scenario in one process.

Each frame: every agent runs the same step the robot-agent process runs on the world's truth,
then the world (:class:`sim.world.SimWorld`, the one ``fleet-sim`` drives, over the engine
chosen by name) holds each command for one frame period, through the robot's base (its model's
0.01 resolution and limits), and steps its engine. Same file, same numbers, by construction.

The details are in docs/runtime.md, "`lab/eval/evaluate.py`".
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from fleet.config.bind import robot_params
from fleet.config.paths import TargetPaths, frame_count, frame_times, robot_poses
from fleet.config.schema import Scenario
from fleet.control.agent import AgentStep, StepResult, first_frame_slots, robot_step
from fleet.control.formation import reference_positions
from fleet.control.occlusion import LastSeen
from fleet.control.params import ControlParams
from fleet.control.pid import PidState, PidTerms
from fleet.control.standoff import Progress
from fleet.control.target_speed import TargetSpeeds
from fleet.control.types import FloatArray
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
from sim.engine import EngineName, Truth
from sim.world import SimWorld


class Evaluation(NamedTuple):
    report: Report
    trace: Trace
    record: RunRecord


FrameHook = Callable[[int, float, FrameMetrics], None]
Engine = EngineName
ENGINES: tuple[Engine, ...] = ("kinematic", "pybullet")
"""The engines of ``fleet eval --engine`` (:data:`sim.engine.ENGINES` adds the trivial one)."""
ActiveFlags = tuple[bool, ...] | None  # which robots are in the active set (None: all)

_STILL = PidTerms((0.0, 0.0), (0.0, 0.0), (0.0, 0.0))


def idle_result(pose: list[float]) -> StepResult:
    """What an inactive robot's agent reports in the trace: zero, its goal where it stands."""
    here = (pose[0], pose[1])
    return StepResult(0.0, 0.0, (0.0, 0.0), (0.0, 0.0), 0.0, here, here, here, 0.0, _STILL)


@dataclass
class _Agents:
    """Every robot's agent step and what it carries from frame to frame, as the robot-agent
    process carries it."""

    steps: list[AgentStep]
    states: list[PidState]
    # each agent's stand-off state (fleet.control.standoff)
    progress: list[Progress | None]
    # the agents' memory of where each robot was last seen (fleet.control.occlusion): every
    # frame here has every robot, so it gives no ghost, but it is the robot-agent's path
    last_seen: LastSeen
    # each target's speed bound for the filters, from its last frames, as every agent's
    target_speeds: TargetSpeeds

    @classmethod
    def of(
        cls, scenario: Scenario, per_robot: Sequence[ControlParams], slots: tuple[int, ...] | None
    ) -> _Agents:
        n_r = len(scenario.robots)
        radii = [r.spec.body_radius for r in scenario.robots]
        return cls(
            [robot_step(per_robot[k], radii, k, slots) for k in range(n_r)],
            [PidState() for _ in range(n_r)],
            [None] * n_r,
            LastSeen([p.v_max for p in per_robot], radii),
            TargetSpeeds(scenario.safety.target_speed_max),
        )

    def goal_jump(
        self,
        t: float,
        robots: list[list[float]],
        targets: list[list[float]],
        before: ActiveFlags,
        after: ActiveFlags,
    ) -> float:
        """The largest distance (m) between a robot's goal under ``before`` and under
        ``after``, on the same frame, over the robots active in both (0 when none is)."""
        n = len(self.steps)
        old = before if before is not None else (True,) * n
        new = after if after is not None else (True,) * n
        jump = 0.0
        for i, agent in enumerate(self.steps):
            if old[i] and new[i]:
                a = agent(self.states[i], t, robots, targets, None, before)[0].desired
                b = agent(self.states[i], t, robots, targets, None, after)[0].desired
                jump = max(jump, float(np.hypot(b[0] - a[0], b[1] - a[1])))
        return jump

    def step(
        self,
        t: float,
        pose_rows: list[list[float]],
        target_rows: list[list[float]],
        mask: ActiveFlags,
    ) -> list[StepResult]:
        """Every agent's step of the frame at ``t``; an inactive robot's is zero, and its PID
        starts over when it is back."""
        ghosts = self.last_seen.update(t, pose_rows, None)
        speeds = self.target_speeds.update(t, target_rows)
        results = []
        for i, agent in enumerate(self.steps):
            if mask is not None and not mask[i]:  # out: zero, and a fresh PID when back
                result, self.states[i] = idle_result(pose_rows[i]), PidState()
                self.progress[i] = None
            else:
                result, self.states[i] = agent(
                    self.states[i],
                    t,
                    pose_rows,
                    target_rows,
                    None,
                    mask,
                    ghosts=ghosts,
                    target_speeds=speeds,
                    progress=self.progress[i],
                )
                self.progress[i] = result.progress
            results.append(result)
        return results


@dataclass
class _Log:
    """What the run logs frame by frame, for the record, the report and the trace."""

    robots: FloatArray
    targets: FloatArray
    commands: FloatArray
    active: NDArray[np.bool_]
    infeasible: NDArray[np.bool_]
    slack: FloatArray
    goal_distance: FloatArray  # m, each agent's |u_i|: NaN when out
    in_set: NDArray[np.bool_] | None
    physical: NDArray[np.bool_]
    scene: NDArray[np.bool_]
    contact_points: list[FloatArray] = field(default_factory=list)
    internals: list[list[StepResult]] = field(default_factory=list)
    frames: list[FrameMetrics] = field(default_factory=list)
    changes: list[Change] = field(default_factory=list)

    @classmethod
    def empty(cls, steps: int, n_r: int, n_t: int, dropouts: bool) -> _Log:
        return cls(
            robots=np.empty((steps, n_r, 3)),
            targets=np.empty((steps, n_t, 2)),
            commands=np.empty((steps, n_r, 2)),
            active=np.zeros((steps, n_r), dtype=bool),
            infeasible=np.zeros((steps, n_r), dtype=bool),
            slack=np.zeros((steps, n_r)),
            goal_distance=np.full((steps, n_r), np.nan),
            in_set=np.ones((steps, n_r), dtype=bool) if dropouts else None,
            physical=np.zeros(steps, dtype=bool),
            scene=np.zeros(steps, dtype=bool),
        )

    def world(self, k: int, truth: Truth) -> tuple[FloatArray, FloatArray]:
        """Log frame ``k``'s world: its poses and targets, and the engine's contacts of the
        physics steps that led to it; the poses and the targets."""
        poses, targets = truth.poses(), truth.target_xy
        self.robots[k] = poses
        self.targets[k] = targets
        if truth.contacts is not None:
            self.physical[k], self.scene[k] = truth.contacts.physical, truth.contacts.scene
            self.contact_points.append(truth.contacts.xy())
        return poses, targets

    def results(self, k: int, results: list[StepResult], mask: ActiveFlags) -> None:
        """Frame ``k``'s agents' results."""
        for i, result in enumerate(results):
            if mask is None or mask[i]:
                self.goal_distance[k, i] = math.hypot(*result.u)
            self.commands[k, i] = (result.v, result.w)
            self.active[k, i] = result.safety_active
            self.infeasible[k, i] = result.safety_infeasible
            self.slack[k, i] = result.safety_slack
        self.internals.append(results)


def _meter(scenario: Scenario, params: ControlParams, slots: tuple[int, ...] | None) -> FrameMeter:
    reference = reference_positions(len(scenario.robots), params.d0)
    return FrameMeter(
        reference if slots is None else reference[list(slots)],
        params.d,
        d0=params.d0,
        slots=slots,
        body_radii=np.asarray([r.spec.body_radius for r in scenario.robots]),
        target_radius=scenario.safety.target_radius,
        arena=None if scenario.arena is None else scenario.arena.bounds,
        obstacles=tuple((o.center[0], o.center[1], o.radius) for o in scenario.obstacles),
    )


def _run(
    scenario: Scenario,
    per_robot: Sequence[ControlParams],
    world: SimWorld,
    on_frame: FrameHook | None,
) -> _Log:
    """Every frame of ``scenario`` in ``world``: measure, step the agents, step the world;
    ``per_robot``, each robot's parameters, bound once (only the speed limits differ)."""
    params = per_robot[0]
    n_r, steps, dt = len(scenario.robots), frame_count(scenario), 1.0 / scenario.rate
    times = frame_times(scenario)
    start = TargetPaths.of(scenario).at(float(times[0])).tolist()  # on the paths, any engine
    slots = first_frame_slots(params.order, robot_poses(scenario).tolist(), start)
    agents = _Agents.of(scenario, per_robot, slots)
    meter = _meter(scenario, params, slots)
    radius = scenario.safety.target_radius
    target_radii = np.array(
        [t.radius if t.radius is not None else radius for t in scenario.targets]
    )
    radius_column = target_radii.tolist()
    log = _Log.empty(steps, n_r, len(scenario.targets), bool(scenario.dropouts))
    previous: ActiveFlags = None
    for k in range(steps):
        t = float(times[k])
        poses, targets = log.world(k, world.truth(t))
        mask = scenario.active_at(t)
        if log.in_set is not None and mask is not None:
            log.in_set[k] = mask
        log.frames.append(meter(poses, targets, target_radii, mask))
        if on_frame is not None:
            on_frame(k, t, log.frames[-1])
        # The step takes Python rows: one conversion per frame, shared by every agent.
        pose_rows = poses.tolist()
        target_rows = [[x, y, r] for (x, y), r in zip(targets.tolist(), radius_column, strict=True)]
        if mask != previous:
            jump = agents.goal_jump(t, pose_rows, target_rows, previous, mask)
            log.changes.append(Change(k, mask if mask is not None else (True,) * n_r, jump))
            previous = mask
        log.results(k, agents.step(t, pose_rows, target_rows, mask), mask)
        if k == steps - 1:
            break  # the last frame's commands act on no frame
        for robot, (v, w) in zip(world.robot_ids, log.commands[k].tolist(), strict=True):
            world.command(robot, v, w)
        world.step(dt)
    return log


def evaluate(
    scenario: Scenario, on_frame: FrameHook | None = None, engine: Engine = "kinematic"
) -> Evaluation:
    """Run ``scenario`` in lockstep and measure it; ``on_frame(k, t, metrics)`` after each
    frame is measured (progress lines).

    ``engine = "pybullet"`` runs the same agents' steps in the physics world
    (:class:`sim.physics.PybulletEngine`) instead of the exact unicycle: the robots' poses and
    the dynamic targets' positions are the engine's at each frame, and the report counts the
    frames with an engine contact (``physical_contacts``: robot-robot or robot-target;
    ``physical_scene_contacts``: robot-wall or robot-obstacle)."""
    per_robot = robot_params(scenario)  # bound once
    params = per_robot[0]
    world = SimWorld.from_scenario(scenario, engine=engine, lockstep=True)
    try:
        log = _run(scenario, per_robot, world, on_frame)
    finally:
        world.close()
    collides = world.engine.collides
    robot_ids = [r.id for r in scenario.robots]
    record = record_run(
        log.frames,
        log.commands,
        scenario.rate,
        log.active,
        filter_infeasible=log.infeasible,
        filter_slack=log.slack,
        positions=log.robots[..., :2],
        goal_distance=log.goal_distance,
    )
    report = summarize(
        record,
        scenario=scenario.name,
        method=params.method,
        robot_ids=robot_ids,
        n_t=len(scenario.targets),
        d=params.d,
        duration=scenario.duration,
        gains=dataclasses.asdict(params.gains),
        order=params.order,
        safety=params.safety is not None,
        reformation=reformations(log.changes, record, robot_ids),
        engine=engine,
        physical_contacts=int(log.physical.sum()) if collides else None,
        physical_scene_contacts=int(log.scene.sum()) if collides else None,
    )
    trace = Trace(
        frame_times(scenario),
        log.robots,
        log.targets,
        log.commands,
        log.internals,
        log.frames,
        contacts=log.contact_points if collides else None,
        active=log.in_set,
    )
    return Evaluation(report, trace, record)

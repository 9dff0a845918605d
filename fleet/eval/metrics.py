"""Quality metrics of an encirclement run (paper Sec. VI, eqs. 28-29, and beyond).

Conventions, so that numbers compare across tools: a run is ``steps`` frames at t_k = k/rate;
each frame's metrics are taken on the poses of that frame, before its command acts; run values
are means over frames (e_Amax and the minima are taken over frames); "settled" means frames
k >= steps / 2. Metrics never trust an agent's internals: g_i and the hull are recomputed here.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import msgspec
import numpy as np
from numpy.typing import NDArray

from fleet.control.agent import surface_point
from fleet.control.geometry import convex_hull, distance_to_hull, hull_center
from fleet.control.robots import COLLISION_DISTANCE, WAFFLE_PI

FloatArray = NDArray[np.float64]


def pair_angles(
    vectors: FloatArray, pairs: tuple[NDArray[np.intp], NDArray[np.intp]] | None = None
) -> FloatArray:
    """Angles in [0, pi] between every pair i < j of 2-D vectors (eqs. 1-2), shape (n(n-1)/2,).

    Computed as atan2(|a x b|, a . b), which equals the paper's arccos form but keeps full
    precision near 0 and pi and is 0 (not NaN) for a zero vector.
    """
    i, j = np.triu_indices(len(vectors), k=1) if pairs is None else pairs
    a, b = vectors[i], vectors[j]
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    dot = a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]
    return np.arctan2(np.abs(cross), dot)


class FrameMetrics(NamedTuple):
    e_A: float  # rad, mean |beta_ij - alpha_ij| over pairs (eq. 28)
    e_Amax: float  # rad, max over pairs
    g_error: FloatArray  # m, | ||q_ri - g_i|| - d | per robot (the summand of eq. 29)
    clearance: FloatArray  # m, distance of each robot to the target hull polygon, 0 inside
    min_robot_distance: float  # m, closest pair of robots
    min_target_distance: float  # m, closest robot-target pair (all targets, not only the hull)
    c_error: FloatArray | None = None  # m, |clearance - d| per robot: the true-clearance error
    target_contact: bool = False  # some robot's body overlaps some target's
    robot_contact: bool = False  # two robots' bodies overlap
    arena_violation: bool = False  # some robot's body is (partly) outside the arena
    obstacle_contact: bool = False  # some robot's body touches an obstacle


class FrameMeter:
    """Computes FrameMetrics for one team against its reference configuration.

    ``reference`` is in slot order as the team uses it (row k is robot k's q*), so the pair
    angles follow the slot assignment in use. Contacts use each body's own radius: the robots'
    ``body_radii`` (default a Waffle Pi's), the targets' radii (given per frame, or
    ``target_radius``), the ``arena`` rectangle ``(x_min, x_max, y_min, y_max)`` and the
    ``obstacles`` ``(x, y, radius)``.
    """

    def __init__(
        self,
        reference: FloatArray,
        d: float,
        *,
        body_radii: FloatArray | None = None,
        target_radius: float = WAFFLE_PI.body_radius,
        arena: tuple[float, float, float, float] | None = None,
        obstacles: tuple[tuple[float, float, float], ...] = (),
    ) -> None:
        self.pairs = np.triu_indices(len(reference), k=1)
        self.alpha = pair_angles(reference - reference.mean(axis=0), self.pairs)
        self.d = d
        n = len(reference)
        self.body = (
            np.full(n, WAFFLE_PI.body_radius) if body_radii is None else np.asarray(body_radii)
        )
        self.pair_contact = (self.body[:, None] + self.body[None, :])[self.pairs]
        self.target_radius = target_radius
        self.arena = arena
        self.obstacles = np.asarray(obstacles, dtype=np.float64).reshape(-1, 3)

    def __call__(
        self, robots: FloatArray, targets: FloatArray, target_radii: FloatArray | None = None
    ) -> FrameMetrics:
        """``robots`` (n_r, 2 or 3), ``targets`` (n_t, 2), both in world coordinates;
        ``target_radii`` (n_t,), m (default: the meter's ``target_radius`` for every one)."""
        xy = robots[:, :2]
        hull = convex_hull(targets.tolist())
        center = hull_center(hull)
        angle_err = np.abs(pair_angles(xy - np.asarray(center), self.pairs) - self.alpha)
        g_error = np.empty(len(xy))
        clearance = np.empty(len(xy))
        for k, (x, y) in enumerate(xy.tolist()):
            gx, gy = surface_point(hull, center, (x, y), (1.0, 0.0))
            g_error[k] = abs(math.hypot(x - gx, y - gy) - self.d)
            clearance[k] = distance_to_hull(hull, (x, y))
        rr = np.linalg.norm(xy[:, None, :] - xy[None, :, :], axis=-1)
        rt = np.linalg.norm(xy[:, None, :] - targets[None, :, :], axis=-1)
        radii = np.full(len(targets), self.target_radius) if target_radii is None else target_radii
        body = self.body[:, None]
        arena_violation = False
        if self.arena is not None:
            x_min, x_max, y_min, y_max = self.arena
            b = self.body
            arena_violation = bool(
                np.any(
                    (xy[:, 0] - b < x_min)
                    | (xy[:, 0] + b > x_max)
                    | (xy[:, 1] - b < y_min)
                    | (xy[:, 1] + b > y_max)
                )
            )
        obstacle_contact = False
        if len(self.obstacles):
            ro = np.linalg.norm(xy[:, None, :] - self.obstacles[None, :, :2], axis=-1)
            obstacle_contact = bool(np.any(ro < body + self.obstacles[None, :, 2]))
        return FrameMetrics(
            e_A=float(angle_err.mean()),
            e_Amax=float(angle_err.max()),
            g_error=g_error,
            clearance=clearance,
            min_robot_distance=float(rr[self.pairs].min()) if len(xy) > 1 else math.inf,
            min_target_distance=float(rt.min()),
            c_error=np.abs(clearance - self.d),
            target_contact=bool(np.any(rt < body + radii[None, :])),
            robot_contact=bool(np.any(rr[self.pairs] < self.pair_contact)),
            arena_violation=arena_violation,
            obstacle_contact=obstacle_contact,
        )


class RobotReport(msgspec.Struct, frozen=True, kw_only=True):
    e_g: float
    e_g_settled: float
    mean_V: float
    min_clearance: float
    turns_settled: float
    e_c: float  # m, mean |distance to the hull polygon - d|
    e_c_settled: float


class Report(msgspec.Struct, frozen=True, kw_only=True):
    """What ``fleet eval`` (and later ``fleet up``) writes as report.json."""

    scenario: str
    method: str
    n_r: int
    n_t: int
    d: float
    duration: float
    rate: float
    steps: int
    e_At: float
    e_Amax: float
    e_g: float
    e_A_settled: float
    e_g_settled: float
    min_clearance: float
    min_clearance_settled: float
    min_robot_distance: float
    min_target_distance: float
    collisions: int
    robot_collisions: int
    e_c: float  # m, mean |distance(robot, hull polygon) - d|: the true-clearance error
    e_c_settled: float
    min_robot_target_distance: float  # m, the smallest robot-target centre distance
    target_contacts: int  # frames with a robot's body overlapping a target's
    robot_contacts: int  # frames with two robots' bodies overlapping
    arena_violations: int  # frames with a robot's body outside the arena
    obstacle_contacts: int  # frames with a robot's body touching an obstacle
    filter_active: float  # fraction of agent steps in which the safety filter changed the command
    filter_infeasible: int  # agent steps in which no command met every constraint
    order: str  # the slot assignment that ran: "angular" or "listed"
    safety: bool  # whether the safety filter ran
    mean_V: float
    characteristic_radius: float
    turns_settled: float
    gains: dict[str, float]
    per_robot: dict[str, RobotReport]


class RunRecord(NamedTuple):
    """Per-frame series of a run, the input of ``summarize``."""

    e_A: FloatArray  # (steps,)
    e_Amax: FloatArray  # (steps,)
    g_error: FloatArray  # (steps, n_r)
    clearance: FloatArray  # (steps, n_r)
    min_robot_distance: FloatArray  # (steps,)
    min_target_distance: FloatArray  # (steps,)
    commands: FloatArray  # (steps, n_r, 2): v m/s, w rad/s applied after each frame
    rate: float  # Hz
    c_error: FloatArray  # (steps, n_r) m
    contacts: NDArray[np.bool_]  # (steps, 4): target, robot, arena, obstacle contact per frame
    filter_active: NDArray[np.bool_]  # (steps, n_r): the filter changed that agent's command
    filter_infeasible: NDArray[np.bool_]  # (steps, n_r)


def record_run(
    frames: list[FrameMetrics],
    commands: FloatArray,
    rate: float,
    filter_active: NDArray[np.bool_] | None = None,
    filter_infeasible: NDArray[np.bool_] | None = None,
) -> RunRecord:
    """The per-frame series of ``frames``; ``filter_*`` (steps, n_r) from the agents' steps."""
    shape = commands.shape[:2]
    return RunRecord(
        e_A=np.array([f.e_A for f in frames]),
        e_Amax=np.array([f.e_Amax for f in frames]),
        g_error=np.array([f.g_error for f in frames]),
        clearance=np.array([f.clearance for f in frames]),
        min_robot_distance=np.array([f.min_robot_distance for f in frames]),
        min_target_distance=np.array([f.min_target_distance for f in frames]),
        commands=commands,
        rate=rate,
        c_error=np.array(
            [f.c_error if f.c_error is not None else np.full(shape[1], np.nan) for f in frames]
        ).reshape(len(frames), shape[1]),
        contacts=np.array(
            [
                (f.target_contact, f.robot_contact, f.arena_violation, f.obstacle_contact)
                for f in frames
            ],
            dtype=bool,
        ).reshape(len(frames), 4),
        filter_active=np.zeros(shape, bool) if filter_active is None else filter_active,
        filter_infeasible=(
            np.zeros(shape, bool) if filter_infeasible is None else filter_infeasible
        ),
    )


def summarize(
    run: RunRecord,
    *,
    scenario: str,
    method: str,
    robot_ids: list[str],
    n_t: int,
    d: float,
    duration: float,
    gains: dict[str, float],
    characteristic_radius: float = WAFFLE_PI.characteristic_radius,
    order: str = "listed",
    safety: bool = False,
) -> Report:
    """Run values from the per-frame series, with the conventions of this module."""
    steps = len(run.e_A)
    if steps == 0:
        raise ValueError("summarize: the run has no frames")
    # Settled frames are k >= steps / 2; a one-frame run keeps its only frame.
    settled = slice(min((steps + 1) // 2, steps - 1), steps)
    v, w = run.commands[..., 0], run.commands[..., 1]
    V = np.sqrt(v**2 + (characteristic_radius * w) ** 2)  # (steps, n_r)
    turns = np.abs(w[settled]).sum(axis=0) / run.rate / (2.0 * math.pi)
    per_robot = {
        rid: RobotReport(
            e_g=float(run.g_error[:, k].mean()),
            e_g_settled=float(run.g_error[settled, k].mean()),
            mean_V=float(V[:, k].mean()),
            min_clearance=float(run.clearance[:, k].min()),
            turns_settled=float(turns[k]),
            e_c=float(run.c_error[:, k].mean()),
            e_c_settled=float(run.c_error[settled, k].mean()),
        )
        for k, rid in enumerate(robot_ids)
    }
    return Report(
        scenario=scenario,
        method=method,
        n_r=len(robot_ids),
        n_t=n_t,
        d=d,
        duration=duration,
        rate=run.rate,
        steps=steps,
        e_At=float(run.e_A.mean()),
        e_Amax=float(run.e_Amax.max()),
        e_g=float(run.g_error.mean()),
        e_A_settled=float(run.e_A[settled].mean()),
        e_g_settled=float(run.g_error[settled].mean()),
        min_clearance=float(run.clearance.min()),
        min_clearance_settled=float(run.clearance[settled].min()),
        min_robot_distance=float(run.min_robot_distance.min()),
        min_target_distance=float(run.min_target_distance.min()),
        collisions=int((run.min_target_distance < COLLISION_DISTANCE).sum()),
        robot_collisions=int((run.min_robot_distance < COLLISION_DISTANCE).sum()),
        e_c=float(run.c_error.mean()),
        e_c_settled=float(run.c_error[settled].mean()),
        min_robot_target_distance=float(run.min_target_distance.min()),
        target_contacts=int(run.contacts[:, 0].sum()),
        robot_contacts=int(run.contacts[:, 1].sum()),
        arena_violations=int(run.contacts[:, 2].sum()),
        obstacle_contacts=int(run.contacts[:, 3].sum()),
        filter_active=float(run.filter_active.mean()) if run.filter_active.size else 0.0,
        filter_infeasible=int(run.filter_infeasible.sum()),
        order=order,
        safety=safety,
        mean_V=float(V.mean()),
        characteristic_radius=characteristic_radius,
        turns_settled=float(turns.max()),
        gains=gains,
        per_robot=per_robot,
    )

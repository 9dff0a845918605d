"""Quality metrics of an encirclement run (paper Sec. VI, eqs. 28-29, and beyond).

Conventions, so that numbers compare across tools: a run is ``steps`` frames at t_k = k/rate;
each frame's metrics are taken on the poses of that frame, before its command acts; run values
are means over frames (e_Amax and the minima are taken over frames); "settled" means frames
k >= steps / 2. Metrics never trust an agent's internals: g_i and the hull are recomputed here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import msgspec
import numpy as np
from numpy.typing import NDArray

from fleet.control.formation import active_reference
from fleet.control.geometry import convex_hull, hull_center
from fleet.control.robots import COLLISION_DISTANCE, WAFFLE_PI
from fleet.control.standoff import FAR_M
from fleet.control.types import FloatArray
from lab.eval.hull_arrays import hull_distances, surface_points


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

    A frame may say which robots are active (re-formation): e_A is then taken over the pairs of
    active robots against the active set's reference (``active_reference(active, d0, slots)``,
    the one the agents build; ``d0`` and ``slots`` say how), g_i, clearance and c_error are
    NaN for the inactive robots, and contacts count every body, the stopped ones too.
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
        d0: float = 1.0,
        slots: Sequence[int] | None = None,
    ) -> None:
        self.pairs = np.triu_indices(len(reference), k=1)
        self.d0 = d0
        self.slots = None if slots is None else list(slots)
        # Per active set: (its pairs, as robot indices, and their reference angles).
        self._formations: dict[
            tuple[bool, ...], tuple[tuple[NDArray[np.intp], NDArray[np.intp]], FloatArray]
        ] = {}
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

    def formation(
        self, active: tuple[bool, ...]
    ) -> tuple[tuple[NDArray[np.intp], NDArray[np.intp]], FloatArray]:
        """The pairs of active robots (robot indices) and their angles in the active set's
        reference, built once per set."""
        cached = self._formations.get(active)
        if cached is None:
            members = np.flatnonzero(active)
            reference = active_reference(active, self.d0, self.slots)
            i, j = np.triu_indices(len(members), k=1)
            alpha = pair_angles(reference - reference.mean(axis=0), (i, j))
            cached = self._formations[active] = ((members[i], members[j]), alpha)
        return cached

    def __call__(
        self,
        robots: FloatArray,
        targets: FloatArray,
        target_radii: FloatArray | None = None,
        active: tuple[bool, ...] | None = None,
    ) -> FrameMetrics:
        """``robots`` (n_r, 2 or 3), ``targets`` (n_t, 2), both in world coordinates;
        ``target_radii`` (n_t,), m (default: the meter's ``target_radius`` for every one);
        ``active`` (n_r,) the robots in the formation (None: every one)."""
        xy = robots[:, :2]
        hull = convex_hull(targets.tolist())
        center = hull_center(hull)
        pairs, alpha = (self.pairs, self.alpha) if active is None else self.formation(active)
        angle_err = np.abs(pair_angles(xy - np.asarray(center), pairs) - alpha)
        g = surface_points(hull, center, xy)
        g_error = np.abs(np.hypot(xy[:, 0] - g[:, 0], xy[:, 1] - g[:, 1]) - self.d)
        clearance = hull_distances(hull, xy)
        if active is not None:  # a stopped robot has no goal
            stopped = ~np.asarray(active, dtype=bool)
            g_error[stopped] = clearance[stopped] = math.nan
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
            e_A=float(angle_err.mean()) if len(angle_err) else 0.0,
            e_Amax=float(angle_err.max()) if len(angle_err) else 0.0,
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
    stuck_s: float = 0.0  # s, the robot's longest stuck span (stuck_spans)


# A robot is stuck while its net speed, its displacement over the last STUCK_WINDOW_S divided by
# that window, stays under STUCK_SPEED while it is more than FAR_M from its goal; it counts in
# ``stuck_robots`` when that lasts more than STUCK_S (docs/safety.md, Stand-offs).
STUCK_WINDOW_S = 1.0  # s
STUCK_SPEED = 0.01  # m/s
STUCK_S = 10.0  # s


def stuck_spans(
    positions: FloatArray,
    goal_distance: FloatArray,
    rate: float,
    *,
    window_s: float = STUCK_WINDOW_S,
    speed: float = STUCK_SPEED,
    far: float = FAR_M,
) -> FloatArray:
    """Each robot's longest stuck span, s: shape (n_r,), from its ``positions`` (steps, n_r, 2),
    m, and its distance to its goal (steps, n_r), m (NaN: no goal, never stuck), at ``rate`` Hz.

    Frame k is stuck when the net speed ``|x_k - x_{k-W}| / window_s`` (W = round(window_s *
    rate) frames; frames k < W have no window and are not stuck) is under ``speed`` and the goal
    is more than ``far`` away; a span is a run of stuck frames, its length (frames) / rate."""
    steps, n = goal_distance.shape
    if positions.shape != (steps, n, 2):
        raise ValueError(
            f"stuck_spans: positions must have shape ({steps}, {n}, 2), got {positions.shape}"
        )
    if not (math.isfinite(rate) and rate > 0.0 and math.isfinite(window_s) and window_s > 0.0):
        raise ValueError(f"stuck_spans: rate and window_s must be > 0, got {rate}, {window_s}")
    w = max(1, round(window_s * rate))
    stuck = np.zeros((steps, n), dtype=bool)
    if steps > w:
        step = positions[w:] - positions[:-w]
        net = np.hypot(step[..., 0], step[..., 1]) / (w / rate)
        with np.errstate(invalid="ignore"):
            stuck[w:] = (net < speed) & (goal_distance[w:] > far)
    edges = np.diff(np.pad(stuck, ((1, 1), (0, 0))).astype(np.int8), axis=0).T  # (n, steps+1)
    starts, ends = np.argwhere(edges == 1), np.argwhere(edges == -1)  # by robot, then frame
    longest = np.zeros(n)
    np.maximum.at(longest, starts[:, 0], (ends[:, 1] - starts[:, 1]) / rate)
    return longest


REFORMED_E_A = 0.02  # rad: the e_A below which a changed active set counts as re-formed


class Reformation(msgspec.Struct, frozen=True, kw_only=True):
    """One change of the active set in a run (``[[dropouts]]``), and how the team re-formed."""

    t: float  # s, the first frame with the new set
    active: list[str]  # the robots of the new set, in robot order
    max_goal_jump_m: float  # m, the largest move of a goal (desired position) at the change,
    # among the robots active before and after: the same frame's goal under each set
    reform_s: float | None  # s from t to the first frame with e_A <= REFORMED_E_A against the
    # new set's reference, before the next change; None if that never came
    contacts: int  # frames from t to the next change with any contact (bodies, arena, obstacles)


class Change(NamedTuple):
    """Where the active set changed in a run, for :func:`reformations`."""

    frame: int  # first frame with the new set
    active: tuple[bool, ...]  # the new set, in robot order
    max_goal_jump: float  # m


def reformations(
    changes: Sequence[Change], run: RunRecord, robot_ids: Sequence[str]
) -> list[Reformation]:
    """One :class:`Reformation` per change, from the run's per-frame series."""
    steps = len(run.e_A)
    out = []
    for n, change in enumerate(changes):
        k = change.frame
        end = changes[n + 1].frame if n + 1 < len(changes) else steps
        reached = np.flatnonzero(run.e_A[k:end] <= REFORMED_E_A)
        out.append(
            Reformation(
                t=k / run.rate,
                active=[rid for rid, a in zip(robot_ids, change.active, strict=True) if a],
                max_goal_jump_m=float(change.max_goal_jump),
                reform_s=float(reached[0] / run.rate) if len(reached) else None,
                contacts=int(run.contacts[k:end].any(axis=1).sum()),
            )
        )
    return out


def _mean(x: FloatArray) -> float:
    """The mean of ``x``, of its non-NaN entries when some are NaN (robots out of the active
    set); NaN when all are. Without NaN, ``x.mean()`` itself (the same bits as before)."""
    nan = np.isnan(x)
    if not nan.any():
        return float(x.mean())
    return float(x[~nan].mean()) if not nan.all() else math.nan


def _min(x: FloatArray) -> float:
    """The minimum of ``x``'s non-NaN entries (see :func:`_mean`)."""
    nan = np.isnan(x)
    if not nan.any():
        return float(x.min())
    return float(x[~nan].min()) if not nan.all() else math.nan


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
    stuck_robots: int = 0  # robots stuck (stuck_spans) for more than STUCK_S at some time
    stuck_s_max: float = 0.0  # s, the longest stuck span of any robot
    order: str  # the slot assignment that ran: "angular" or "listed"
    safety: bool  # whether the safety filter ran
    mean_V: float
    characteristic_radius: float
    turns_settled: float
    gains: dict[str, float]
    per_robot: dict[str, RobotReport]
    reformation: list[Reformation] = msgspec.field(default_factory=list)  # active set changes
    engine: str = "kinematic"  # the world the run moved in: "kinematic" or "pybullet"
    physical_contacts: int | None = None  # pybullet: frames with an engine contact point
    # (distance <= 0) between two robots or a robot and a target in the physics steps that
    # led to the frame; None for the kinematic engine, which has only the geometric counts
    physical_scene_contacts: int | None = None  # likewise, a robot and a wall or obstacle
    # m/s, the largest violation the filter chose when its constraints conflicted (0: none):
    # max over steps and constraints of (a . u - b) / |a|, a speed (docs/safety.md)
    filter_slack_max: float = 0.0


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
    filter_slack: FloatArray | None = None  # (steps, n_r) m/s, the violation chosen; None: 0
    positions: FloatArray | None = None  # (steps, n_r, 2) m, the robots' centres
    goal_distance: FloatArray | None = None  # (steps, n_r) m, each agent's |u_i| (NaN: none)


def record_run(
    frames: list[FrameMetrics],
    commands: FloatArray,
    rate: float,
    filter_active: NDArray[np.bool_] | None = None,
    *,
    filter_infeasible: NDArray[np.bool_] | None = None,
    filter_slack: FloatArray | None = None,
    positions: FloatArray | None = None,
    goal_distance: FloatArray | None = None,
) -> RunRecord:
    """The per-frame series of ``frames``; ``filter_*`` (steps, n_r) from the agents' steps;
    ``positions`` (steps, n_r, 2) and ``goal_distance`` (steps, n_r), for the stuck figures."""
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
        filter_slack=filter_slack,
        positions=positions,
        goal_distance=goal_distance,
    )


def _stuck(run: RunRecord, n_r: int) -> FloatArray:
    """Each robot's stuck span (s, :func:`stuck_spans`); zeros without the stuck series."""
    if run.positions is None or run.goal_distance is None:
        return np.zeros(n_r)
    return stuck_spans(run.positions, run.goal_distance, run.rate)


def _per_robot(
    run: RunRecord,
    robot_ids: list[str],
    settled: slice,
    V: FloatArray,
    turns: FloatArray,
    stuck: FloatArray,
) -> dict[str, RobotReport]:
    """:func:`summarize`'s figures of each robot: ``settled`` its settled frames, ``V``
    (steps, n_r) the speeds, ``turns`` and ``stuck`` (n_r) the settled turns and stuck spans."""
    return {
        rid: RobotReport(
            e_g=_mean(run.g_error[:, k]),
            e_g_settled=_mean(run.g_error[settled, k]),
            mean_V=float(V[:, k].mean()),
            min_clearance=_min(run.clearance[:, k]),
            turns_settled=float(turns[k]),
            e_c=_mean(run.c_error[:, k]),
            e_c_settled=_mean(run.c_error[settled, k]),
            stuck_s=float(stuck[k]),
        )
        for k, rid in enumerate(robot_ids)
    }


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
    reformation: list[Reformation] | None = None,
    engine: str = "kinematic",
    physical_contacts: int | None = None,
    physical_scene_contacts: int | None = None,
) -> Report:
    """Run values from the per-frame series, with the conventions of this module. A robot
    out of the active set has NaN g_i, clearance and c_error: those means and minima are over
    the active robots' frames."""
    steps = len(run.e_A)
    if steps == 0:
        raise ValueError("summarize: the run has no frames")
    # Settled frames are k >= steps / 2; a one-frame run keeps its only frame.
    settled = slice(min((steps + 1) // 2, steps - 1), steps)
    v, w = run.commands[..., 0], run.commands[..., 1]
    V = np.sqrt(v**2 + (characteristic_radius * w) ** 2)  # (steps, n_r)
    turns = np.abs(w[settled]).sum(axis=0) / run.rate / (2.0 * math.pi)
    n_r = len(robot_ids)
    stuck = _stuck(run, n_r)
    per_robot = _per_robot(run, robot_ids, settled, V, turns, stuck)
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
        e_g=_mean(run.g_error),
        e_A_settled=float(run.e_A[settled].mean()),
        e_g_settled=_mean(run.g_error[settled]),
        min_clearance=_min(run.clearance),
        min_clearance_settled=_min(run.clearance[settled]),
        min_robot_distance=float(run.min_robot_distance.min()),
        min_target_distance=float(run.min_target_distance.min()),
        collisions=int((run.min_target_distance < COLLISION_DISTANCE).sum()),
        robot_collisions=int((run.min_robot_distance < COLLISION_DISTANCE).sum()),
        e_c=_mean(run.c_error),
        e_c_settled=_mean(run.c_error[settled]),
        min_robot_target_distance=float(run.min_target_distance.min()),
        target_contacts=int(run.contacts[:, 0].sum()),
        robot_contacts=int(run.contacts[:, 1].sum()),
        arena_violations=int(run.contacts[:, 2].sum()),
        obstacle_contacts=int(run.contacts[:, 3].sum()),
        filter_active=float(run.filter_active.mean()) if run.filter_active.size else 0.0,
        filter_infeasible=int(run.filter_infeasible.sum()),
        filter_slack_max=(
            float(run.filter_slack.max())
            if run.filter_slack is not None and run.filter_slack.size
            else 0.0
        ),
        stuck_robots=int((stuck > STUCK_S).sum()),
        stuck_s_max=float(stuck.max()) if n_r else 0.0,
        order=order,
        safety=safety,
        mean_V=float(V.mean()),
        characteristic_radius=characteristic_radius,
        turns_settled=float(turns.max()),
        gains=gains,
        per_robot=per_robot,
        reformation=list(reformation or []),
        engine=engine,
        physical_contacts=physical_contacts,
        physical_scene_contacts=physical_scene_contacts,
    )

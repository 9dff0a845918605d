"""Benchmarks that print figures; speed targets are met here, never in timed unit tests.

The details are in docs/control.md, "`lab/bench/control.py`".
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from fleet.control.agent import make_agent_step
from fleet.control.formation import Aligner, Rows, reference_positions
from fleet.control.geometry import convex_hull, hull_center, ray_exit
from fleet.control.params import ControlParams, SafetyParams
from fleet.control.pid import PidState
from fleet.control.robots import WAFFLE_PI
from fleet.control.safety import SafetyFilter
from fleet.control.types import FloatArray

CONTROL_CASES: tuple[tuple[int, int], ...] = ((5, 4), (7, 5), (20, 20), (100, 100))
_FRAMES = 500  # distinct frames per case, cycled
_REPEATS = 3  # timed calls per frame
_WARMUP = 200  # frames stepped before the timed ones
# The packing (m, between centers): a robot is placed 0.66-0.74 m from a body already placed
# (a target or a robot), at least 0.66 m from every robot and 0.6 m from every target. The
# filter's contact distances between look-ahead points are 0.59 m (robot) and 0.54 m
# (target), its cut radii 0.74 m and 0.70 m.
_ROBOT_GAP = 0.66
_TARGET_GAP = 0.6
_SPREAD = 0.08


def _packed(n_r: int, targets: FloatArray, rng: np.random.Generator) -> FloatArray:
    """(n_r, 2) robot positions packed around ``targets`` (n_t, 2), grown from the targets."""
    placed = np.empty((n_r, 2))
    n = 0
    while n < n_r:
        k = int(rng.integers(len(targets) + n))
        parent = targets[k] if k < len(targets) else placed[k - len(targets)]
        angle = rng.uniform(0.0, 2.0 * math.pi)
        gap = rng.uniform(_ROBOT_GAP, _ROBOT_GAP + _SPREAD)
        c = parent + gap * np.array([math.cos(angle), math.sin(angle)])
        if np.min(np.hypot(*(targets - c).T)) < _TARGET_GAP:
            continue
        if n and np.min(np.hypot(*(placed[:n] - c).T)) < _ROBOT_GAP:
            continue
        placed[n] = c
        n += 1
    return placed


def _frames(n_r: int, n_t: int, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    """(frames, n_r, 3) robot poses packed around (frames, n_t, 2) targets, drifting and
    jittered, with random headings."""
    drift = np.linspace(0.0, 1.0, _FRAMES)[:, None, None] * np.array([0.5, 0.2])
    targets = rng.normal(scale=1.0, size=(n_t, 2)) + drift
    targets = targets + rng.normal(scale=0.05, size=targets.shape)
    base = _packed(n_r, targets[0], rng)
    xy = base + drift + rng.normal(scale=0.02, size=(_FRAMES, n_r, 2))
    heading = rng.uniform(-math.pi, math.pi, size=(_FRAMES, n_r, 1))
    return np.concatenate((xy, heading), axis=2), targets


def _pct(samples_ns: list[int] | FloatArray, q: float) -> float:
    return float(np.percentile(np.asarray(samples_ns, dtype=np.float64), q)) / 1e3


def _median_us(fn: Callable[[], object], n: int) -> float:
    clock = time.perf_counter_ns
    out = []
    for _ in range(n):
        t0 = clock()
        fn()
        out.append(clock() - t0)
    return round(_pct(out, 50), 2)


def _filter_figures(
    n_r: int, robots: list[Rows], targets: list[Rows], commands: list[tuple[int, float, float]]
) -> dict[str, object]:
    """What the filter had to do on the timed calls ``(k, v, w)`` (the law's command), and the
    median of one filter call alone over them; none of it is in the step's times."""
    params = SafetyParams()
    radii = [WAFFLE_PI.body_radius] * n_r
    filters = [SafetyFilter(params, radii, i, WAFFLE_PI.v_max, WAFFLE_PI.w_max) for i in range(n_r)]
    clock = time.perf_counter_ns
    counts = []
    active = infeasible = 0
    times = []
    for k, v, w in commands:
        f, i = k % _FRAMES, k % n_r
        counts.append(len(filters[i].constraints(robots[f], targets[f])) - 4)
        t0 = clock()
        out = filters[i](v, w, robots[f], targets[f])
        times.append(clock() - t0)
        active += out.active
        infeasible += out.infeasible
    calls = len(commands)
    return {
        "filter_active": round(active / calls, 4),
        "filter_infeasible": round(infeasible / calls, 4),
        "constraints_mean": round(float(np.mean(counts)), 3),
        "constraints_max": int(max(counts)),
        "filter_median_us": round(_pct(times, 50), 2),
    }


def _bench_case(
    robot_frames: FloatArray, target_frames: FloatArray, safety: bool, iterations: int
) -> dict[str, object]:
    n_r, n_t = robot_frames.shape[1], target_frames.shape[1]
    robots: list[Rows] = robot_frames.tolist()  # the step takes rows
    radius = SafetyParams().target_radius
    targets: list[Rows] = [[[x, y, radius] for x, y in frame] for frame in target_frames.tolist()]
    params = ControlParams(d=1.5, method="hull", safety=SafetyParams() if safety else None)
    steps = [make_agent_step(params, n_r, i) for i in range(n_r)]
    states = [PidState()] * n_r
    clock = time.perf_counter_ns
    raw: list[int] = []
    best: list[int] = []
    commands: list[tuple[int, float, float]] = []  # the law's (v, w) of each timed frame
    for k in range(iterations + _WARMUP):
        f, i = k % _FRAMES, k % n_r
        step, state = steps[i], states[i]
        frame_robots, frame_targets, stamp = robots[f], targets[f], 0.02 * (k + 1)
        times = []
        for _ in range(_REPEATS):
            t0 = clock()
            result, next_state = step(state, stamp, frame_robots, frame_targets)
            times.append(clock() - t0)
        states[i] = next_state
        if k >= _WARMUP:
            raw.extend(times)
            best.append(min(times))
            commands.append((k, result.v - result.safety_dv, result.w - result.safety_dw))
    target_list = targets[0]
    hull = convex_hull(target_list)
    center = hull_center(hull)
    aligner = Aligner(reference_positions(n_r, 1.0))
    xy = robot_frames[0, :, :2].tolist()
    n_parts = max(iterations // 5, 1)
    case: dict[str, object] = {
        "n_r": n_r,
        "n_t": n_t,
        "safety": safety,
        "hull_vertices": len(hull),
        "calls": len(raw),
        "p50_us": round(_pct(raw, 50), 2),
        "p99_us": round(_pct(raw, 99), 2),
        "p99_own_us": round(_pct(best, 99), 2),
        "median_parts_us": {
            "hull": _median_us(lambda: convex_hull(target_list), n_parts),
            "kabsch": _median_us(lambda: aligner.angle(xy), n_parts),
            "exit_point": _median_us(lambda: ray_exit(hull, center, (3.0, 1.0)), n_parts),
        },
    }
    if safety:
        case.update(_filter_figures(n_r, robots, targets, commands))
    return case


def measure_noise(seconds: float = 0.5, threshold_us: float = 10.0) -> dict[str, float]:
    """Interruptions of a spin loop: how often the machine takes the CPU away, and for how long."""
    clock = time.perf_counter_ns
    limit = int(threshold_us * 1e3)
    gaps = []
    prev = start = clock()
    end = start + int(seconds * 1e9)
    while prev < end:
        now = clock()
        if now - prev > limit:
            gaps.append(now - prev)
        prev = now
    return {
        "gaps_per_s": round(len(gaps) / seconds, 1),
        "gap_p50_us": round(_pct(gaps, 50), 1) if gaps else 0.0,
        "gap_p90_us": round(_pct(gaps, 90), 1) if gaps else 0.0,
        "cpu_lost_percent": round(100.0 * sum(gaps) / (seconds * 1e9), 2),
    }


def bench_control(iterations: int = 3000, seed: int = 1) -> dict[str, object]:
    """Time one agent's full step (hull, R, g_i, s_i, u_i, PID, mapping, and the safety filter
    when it is on) per team size, with the filter off and on, on the same frames.

    Each case also times the step's parts, so the growth is visible: the hull is
    O(n_t log n_t), the Kabsch sums O(n_r), the exit point O(hull vertices); with the filter
    on, one filter call alone (``filter_median_us``).
    """
    rng = np.random.default_rng(seed)
    cases = []
    for n_r, n_t in CONTROL_CASES:
        robot_frames, target_frames = _frames(n_r, n_t, rng)
        for safety in (False, True):
            cases.append(_bench_case(robot_frames, target_frames, safety, iterations))
    return {
        "cases": cases,
        "noise": measure_noise(),
        "method": f"{_FRAMES} distinct frames cycled, {_REPEATS} calls each, agent k mod n_r "
        "on frame k; p99_own_us is the p99 over frames of the fastest call",
    }

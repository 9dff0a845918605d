"""Benchmarks that print figures; speed targets are met here, never in timed unit tests.

``fleet bench control`` times one agent's full step on a stream of distinct frames (robots and
targets jittered and drifting, so hull membership changes), each frame three times with the
same state. The frames are Python rows, as the step takes them (the robot-agent's frame reader
builds them, the lockstep evaluator converts each frame once), so converting is not timed. It
reports the raw per-call percentiles and, per frame, the fastest of the three:
the step's own cost for that frame, free of what this shared VM adds on top. The VM's own
noise is measured in the same run by a spin loop (``noise``): on the 2-core development VM
about a thousand interruptions per second of 10-200 us each, which land in ~1 % of 12 us calls
and so set the raw p99.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from fleet.control.agent import make_agent_step
from fleet.control.formation import Aligner, reference_positions
from fleet.control.geometry import convex_hull, hull_center, ray_exit
from fleet.control.params import ControlParams
from fleet.control.pid import PidState

FloatArray = NDArray[np.float64]
CONTROL_CASES: tuple[tuple[int, int], ...] = ((5, 4), (7, 5), (20, 20), (100, 100))
_FRAMES = 500  # distinct frames per case, cycled
_REPEATS = 3  # timed calls per frame


def _frames(n_r: int, n_t: int, rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    """(frames, n_r, 3) robot poses around (frames, n_t, 2) targets, drifting and jittered."""
    drift = np.linspace(0.0, 1.0, _FRAMES)[:, None, None] * np.array([0.5, 0.2])
    targets = rng.normal(scale=1.0, size=(n_t, 2)) + drift
    targets = targets + rng.normal(scale=0.05, size=targets.shape)
    angles = rng.uniform(0.0, 2.0 * math.pi, size=n_r)
    radius = rng.uniform(2.5, 4.0, size=n_r)
    base = np.column_stack((radius * np.cos(angles), radius * np.sin(angles)))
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


def _bench_case(n_r: int, n_t: int, rng: np.random.Generator, iterations: int) -> dict[str, object]:
    robot_frames, target_frames = _frames(n_r, n_t, rng)
    robots, targets = robot_frames.tolist(), target_frames.tolist()  # the step takes rows
    step = make_agent_step(ControlParams(d=1.5), n_r, 0)
    clock = time.perf_counter_ns
    state = PidState()
    raw: list[int] = []
    best: list[int] = []
    for k in range(iterations + 200):  # the first 200 frames warm up
        f = k % _FRAMES
        frame_robots, frame_targets, stamp = robots[f], targets[f], 0.02 * (k + 1)
        times = []
        for _ in range(_REPEATS):
            t0 = clock()
            _, next_state = step(state, stamp, frame_robots, frame_targets)
            times.append(clock() - t0)
        state = next_state
        if k >= 200:
            raw.extend(times)
            best.append(min(times))
    target_list = targets[0]
    hull = convex_hull(target_list)
    center = hull_center(hull)
    aligner = Aligner(reference_positions(n_r, 1.0))
    xy = robot_frames[0, :, :2].tolist()
    n_parts = max(iterations // 5, 1)
    return {
        "n_r": n_r,
        "n_t": n_t,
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
    """Time one agent's full step (hull, R, g_i, s_i, u_i, PID, mapping) per team size.

    Each case also times the step's parts, so the growth is visible: the hull is
    O(n_t log n_t), the Kabsch sums O(n_r), the exit point O(hull vertices).
    """
    rng = np.random.default_rng(seed)
    cases = [_bench_case(n_r, n_t, rng, iterations) for n_r, n_t in CONTROL_CASES]
    return {
        "cases": cases,
        "noise": measure_noise(),
        "method": f"{_FRAMES} distinct frames cycled, {_REPEATS} calls each; p99_own_us is the "
        "p99 over frames of the fastest call",
    }

"""Benchmarks that print figures; speed targets are met here, never in timed unit tests."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from fleet.agent import ControlParams, make_agent_step
from fleet.formation import Aligner, reference_positions
from fleet.geometry import convex_hull, hull_center, ray_exit
from fleet.pid import PidState

CONTROL_CASES: tuple[tuple[int, int], ...] = ((5, 4), (7, 5), (20, 20), (100, 100))


def _scene(n_r: int, n_t: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    targets = rng.normal(scale=1.0, size=(n_t, 2))
    angles = rng.uniform(0.0, 2.0 * math.pi, size=n_r)
    radius = rng.uniform(2.5, 4.0, size=n_r)
    robots = np.column_stack(
        (radius * np.cos(angles), radius * np.sin(angles), rng.uniform(-math.pi, math.pi, n_r))
    )
    return robots, targets


def _percentiles(samples_ns: list[int]) -> tuple[float, float]:
    us = np.asarray(samples_ns, dtype=np.float64) / 1e3
    return float(np.percentile(us, 50)), float(np.percentile(us, 99))


def _time(fn: Callable[[], object], n: int) -> list[int]:
    clock = time.perf_counter_ns
    out = []
    for _ in range(n):
        t0 = clock()
        fn()
        out.append(clock() - t0)
    return out


def _bench_case(n_r: int, n_t: int, rng: np.random.Generator, iterations: int) -> dict[str, object]:
    robots, targets = _scene(n_r, n_t, rng)
    step = make_agent_step(ControlParams(d=1.5), n_r, 0)
    state = PidState()
    stamp = 0.0

    def one() -> None:
        nonlocal state, stamp
        stamp += 0.02  # frames at 50 Hz, so the PID integrates and differentiates
        _, state = step(state, stamp, robots, targets)

    _time(one, 200)  # warm up
    p50, p99 = _percentiles(_time(one, iterations))
    target_list = targets.tolist()
    hull = convex_hull(target_list)
    center = hull_center(hull)
    aligner = Aligner(reference_positions(n_r, 1.0))
    xy = robots[:, :2]
    n_parts = max(iterations // 5, 1)
    parts = {
        "hull_us": _percentiles(_time(lambda: convex_hull(target_list), n_parts))[0],
        "kabsch_us": _percentiles(_time(lambda: aligner.angle(xy), n_parts))[0],
        "exit_point_us": _percentiles(_time(lambda: ray_exit(hull, center, (3.0, 1.0)), n_parts))[
            0
        ],
    }
    return {
        "n_r": n_r,
        "n_t": n_t,
        "hull_vertices": len(hull),
        "iterations": iterations,
        "p50_us": round(p50, 2),
        "p99_us": round(p99, 2),
        "median_parts_us": {k: round(v, 2) for k, v in parts.items()},
    }


def bench_control(iterations: int = 5000, seed: int = 1) -> dict[str, object]:
    """Time one agent's full step (hull, R, g_i, s_i, u_i, PID, mapping) per team size.

    Each case also times the step's parts, so the growth is visible: the hull is
    O(n_t log n_t), the Kabsch sums O(n_r), the exit point O(hull vertices).
    """
    rng = np.random.default_rng(seed)
    return {"cases": [_bench_case(n_r, n_t, rng, iterations) for n_r, n_t in CONTROL_CASES]}

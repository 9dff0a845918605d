"""``python -m lab.bench.meter``: what one frame's metrics cost (``FrameMeter``), the work
``fleet up``'s monitor and the recorder do for every frame.

The bench's team (:func:`lab.bench.transport.team_scenario`: N robots on a ring around 5
targets), its robots jittered off the ring; each frame is measured ``--frames`` times after a
warm-up, and the median printed, in JSON: ``{"robots", "frames", "us_per_frame_median",
"us_per_frame_p90"}``. Usage: ``python -m lab.bench.meter [--robots N] [--frames K]``.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence

import numpy as np

from fleet.config.loader import decode_scenario
from fleet.config.paths import robot_poses, target_positions
from lab.live.monitor import run_meter


def measure(robots: int, frames: int) -> dict[str, float]:
    """The median and p90 of ``frames`` timings of one frame's metrics for ``robots`` robots."""
    from lab.bench.transport import team_scenario

    scenario = decode_scenario(team_scenario(robots, 10.0), "the bench team")
    meter = run_meter(scenario, None)
    rng = np.random.default_rng(1)
    poses = np.asarray(robot_poses(scenario), dtype=np.float64)
    poses[:, :2] += rng.normal(0.0, 0.1, (robots, 2))
    targets = np.asarray(target_positions(scenario, 0.0), dtype=np.float64)
    for _ in range(50):
        meter(poses, targets)
    times = []
    for _ in range(frames):
        start = time.perf_counter()
        meter(poses, targets)
        times.append(time.perf_counter() - start)
    us = np.asarray(times) * 1e6
    return {
        "us_per_frame_median": float(np.median(us)),
        "us_per_frame_p90": float(np.quantile(us, 0.9)),
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lab.bench.meter", description=__doc__)
    parser.add_argument("--robots", type=int, default=50, help="robots of the team (default 50)")
    parser.add_argument("--frames", type=int, default=500, help="timed frames (default 500)")
    args = parser.parse_args(argv)
    if args.robots < 3 or args.frames < 1:
        parser.error("--robots must be at least 3 and --frames at least 1")
    figures = measure(args.robots, args.frames)
    print(json.dumps({"robots": args.robots, "frames": args.frames, **figures}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Frames for the robot-agent tests, built from a scenario's lockstep run (realistic poses)."""

from __future__ import annotations

from collections.abc import Collection
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from fleet.config.loader import load_scenario, load_team
from fleet.config.schema import Scenario, Team
from fleet.eval.evaluate import evaluate
from fleet.wire.messages import Body, Frame, Kind

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "deploy" / "scenarios" / "paper-test1.toml"
FloatArray = NDArray[np.float64]


class Run(NamedTuple):
    """Where the robots and targets of SCENARIO are, frame by frame, in a 10 s lockstep run."""

    scenario: Scenario
    team: Team
    times: FloatArray  # (k,)
    robots: FloatArray  # (k, n, 3)
    targets: FloatArray  # (k, m, 2)


def lockstep_run() -> Run:
    scenario = load_scenario(SCENARIO, ["duration=10"])
    trace = evaluate(scenario).trace
    return Run(scenario, load_team(SCENARIO), trace.times, trace.robots, trace.targets)


def make_frame(
    run: Run,
    k: int,
    *,
    seq: int | None = None,
    invalid: Collection[str] = (),
    absent: Collection[str] = (),
) -> Frame:
    """Frame ``k`` of ``run``: bodies in ``invalid`` are ``valid = false`` (NaN), those in
    ``absent`` are left out."""
    bodies = []
    ids = [r.id for r in run.scenario.robots] + [t.id for t in run.scenario.targets]
    rows = [(*map(float, p),) for p in run.robots[k]] + [
        (float(x), float(y), 0.0) for x, y in run.targets[k]
    ]
    kinds: list[Kind] = ["robot"] * len(run.scenario.robots)
    kinds += ["target"] * len(run.scenario.targets)
    for ident, kind, (x, y, yaw) in zip(ids, kinds, rows, strict=True):
        if ident in absent:
            continue
        if ident in invalid:
            nan = float("nan")
            bodies.append(Body(id=ident, kind=kind, x=nan, y=nan, yaw=nan, valid=False))
        else:
            bodies.append(Body(id=ident, kind=kind, x=x, y=y, yaw=yaw))
    return Frame(seq=k if seq is None else seq, stamp=float(run.times[k]), bodies=bodies)

"""Frames for the robot-agent tests, built from a scenario's lockstep run (realistic poses),
and the rows an agent's step takes from them (each target with its body's radius)."""

from __future__ import annotations

from collections.abc import Collection, Sequence
from pathlib import Path
from typing import NamedTuple

from fleet.config.loader import load_scenario, load_team
from fleet.config.schema import Scenario, Team
from fleet.control.types import FloatArray
from fleet.wire.messages import Body, Frame, Kind
from lab.eval.evaluate import evaluate

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "deploy" / "scenarios" / "paper-test1.toml"  # order = listed, filter idle
# order = angular; with the paper's law the filter changes about half of the commands
LAB_ROOM = ROOT / "deploy" / "scenarios" / "lab-room.toml"
LAB_ROOM_HULL = ("control.method=hull",)


class Run(NamedTuple):
    """Where the robots and targets of a scenario are, frame by frame, in a lockstep run."""

    scenario: Scenario
    team: Team
    times: FloatArray  # (k,)
    robots: FloatArray  # (k, n, 3)
    targets: FloatArray  # (k, m, 2)


def lockstep_run(
    path: Path = SCENARIO, overrides: Sequence[str] = (), duration: float = 10.0
) -> Run:
    """``duration`` s of ``path`` (with ``overrides``) in lockstep; the team with the same
    overrides, as an agent started with them reads it."""
    scenario = load_scenario(path, [*overrides, f"duration={duration:g}"])
    trace = evaluate(scenario).trace
    team = load_team(path, list(overrides))
    return Run(scenario, team, trace.times, trace.robots, trace.targets)


def target_rows(run: Run, k: int) -> list[tuple[float, float, float]]:
    """The targets of frame ``k`` as the agent's frame reader gives them: (x, y, radius)."""
    radii = dict(run.team.target_radii)
    default = run.team.safety.target_radius
    return [
        (float(x), float(y), radii.get(t.id, default))
        for t, (x, y) in zip(run.scenario.targets, run.targets[k].tolist(), strict=True)
    ]


def robot_rows(run: Run, k: int) -> list[tuple[float, float, float]]:
    """The robots of frame ``k`` in team order, as the agent's frame reader gives them."""
    return [(float(x), float(y), float(yaw)) for x, y, yaw in run.robots[k].tolist()]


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

"""A run's per-frame series, the one input of the pictures (``summary.png``, ``fleet compare``).

``fleet eval --out DIR`` and ``fleet up --out DIR`` both write ``DIR/series.npz``, so that any
two runs, lockstep or live, can be drawn side by side later without running them again.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from fleet.control.robots import WAFFLE_PI
from fleet.eval.trace import Trace

FloatArray = NDArray[np.float64]

FILE_NAME = "series.npz"
SUMMARY_NAME = "summary.png"
_ARRAYS = ("times", "robots", "targets", "commands", "e_A", "e_Amax", "a_rot", "clearance", "V")


class RunSeries(NamedTuple):
    """Measured frames of one run, in frame order (k frames, n_r robots, n_t targets)."""

    scenario: str
    method: str  # "hull" | "center"
    d: float  # m, the social safety distance
    robot_ids: list[str]
    times: FloatArray  # (k,) s of simulation time
    robots: FloatArray  # (k, n_r, 3) x m, y m, yaw rad, before the frame's command acts
    targets: FloatArray  # (k, n_t, 2) m; NaN where a target was not seen
    commands: FloatArray  # (k, n_r, 2) v m/s, w rad/s computed from each frame
    e_A: FloatArray  # (k,) rad, eq. 28
    e_Amax: FloatArray  # (k,) rad
    a_rot: FloatArray  # (k,) rad, eq. 8
    clearance: FloatArray  # (k, n_r) m, distance of each robot to the target hull polygon
    V: FloatArray  # (k, n_r) m/s, sqrt(v^2 + (R w)^2) with R the robot's characteristic radius

    def save(self, path: Path) -> None:
        meta = {
            "scenario": self.scenario,
            "method": self.method,
            "d": self.d,
            "robot_ids": self.robot_ids,
        }
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {name: getattr(self, name) for name in _ARRAYS}
        with path.open("wb") as f:
            np.savez_compressed(f, meta=np.array(json.dumps(meta)), **arrays)

    @classmethod
    def load(cls, path: Path) -> RunSeries:
        """The series in ``path`` (a series.npz, or the run directory that holds one)."""
        if path.is_dir():
            path = path / FILE_NAME
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such file (runs written with --out have one)")
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {name: np.asarray(data[name], dtype=np.float64) for name in _ARRAYS}
        return cls(
            scenario=str(meta["scenario"]),
            method=str(meta["method"]),
            d=float(meta["d"]),
            robot_ids=[str(r) for r in meta["robot_ids"]],
            **arrays,
        )


def velocity_norm(
    commands: FloatArray, radius: float = WAFFLE_PI.characteristic_radius
) -> FloatArray:
    """V_i = sqrt(v^2 + (R w)^2) for commands (..., 2)."""
    return np.hypot(commands[..., 0], radius * commands[..., 1])


def from_trace(
    trace: Trace, *, scenario: str, method: str, d: float, robot_ids: list[str]
) -> RunSeries:
    """The series of a lockstep run (``fleet eval``)."""
    return RunSeries(
        scenario=scenario,
        method=method,
        d=d,
        robot_ids=robot_ids,
        times=trace.times,
        robots=trace.robots,
        targets=trace.targets,
        commands=trace.commands,
        e_A=np.array([f.e_A for f in trace.frames]),
        e_Amax=np.array([f.e_Amax for f in trace.frames]),
        a_rot=np.array([steps[0].a_rot for steps in trace.steps]),
        clearance=np.array([f.clearance for f in trace.frames]),
        V=velocity_norm(trace.commands),
    )

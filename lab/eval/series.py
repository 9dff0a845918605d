"""A run's per-frame series, the one input of the pictures (``summary.png``, ``fleet compare``).

``fleet eval --out DIR`` and ``fleet up --out DIR`` both write ``DIR/series.npz``, so that any
two runs, lockstep or live, can be drawn side by side later without running them again.

The scene (the bodies' radii, the arena, the obstacles: :func:`scene_fields` of the scenario)
came later; a file written before it still loads, with Waffle Pi robots, default-sized targets
and neither arena nor obstacles. The closest robot-robot and robot-target distances are
computed from the positions, so every file, old or new, has them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple, TypedDict

import numpy as np

from fleet.config.schema import Safety, Scenario
from fleet.control.robots import WAFFLE_PI
from fleet.control.types import FloatArray
from lab.eval.trace import Trace

FILE_NAME = "series.npz"
SUMMARY_NAME = "summary.png"
_ARRAYS = ("times", "robots", "targets", "commands", "e_A", "e_Amax", "a_rot", "clearance", "V")
_OPTIONAL = ("body_radii", "target_radii", "arena", "obstacles")  # absent from older files
DEFAULT_BODY_RADIUS = WAFFLE_PI.body_radius  # m, a robot's body when the series does not say
DEFAULT_TARGET_RADIUS = Safety().target_radius  # m, a target's body when the series does not say


class RunSeries(NamedTuple):
    """Measured frames of one run, in frame order (k frames, n_r robots, n_t targets)."""

    scenario: str
    method: str  # "hull" | "clearance" | "center"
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
    body_radii: FloatArray | None = None  # (n_r,) m, each robot's body; None: a Waffle Pi's
    target_radii: FloatArray | None = None  # (n_t,) m, each target's body; None: the default
    arena: FloatArray | None = None  # (4,) m, x_min, x_max, y_min, y_max; None: no arena
    obstacles: FloatArray | None = None  # (n_o, 3) m, x, y, radius; None: none

    def robot_radii(self) -> FloatArray:
        """(n_r,) m: each robot's body radius (``DEFAULT_BODY_RADIUS`` when not recorded)."""
        if self.body_radii is not None:
            return np.asarray(self.body_radii, dtype=np.float64)
        return np.full(len(self.robot_ids), DEFAULT_BODY_RADIUS)

    def target_body_radii(self) -> FloatArray:
        """(n_t,) m: each target's body radius (``DEFAULT_TARGET_RADIUS`` when not recorded)."""
        if self.target_radii is not None:
            return np.asarray(self.target_radii, dtype=np.float64)
        return np.full(self.targets.shape[1], DEFAULT_TARGET_RADIUS)

    def min_robot_distance(self) -> FloatArray:
        """(k,) m: the closest pair of robot centres in each frame (NaN with fewer than 2)."""
        xy = self.robots[..., :2]
        if xy.shape[1] < 2:
            return np.full(len(self.times), np.nan)
        i, j = np.triu_indices(xy.shape[1], k=1)
        return _nanmin(np.linalg.norm(xy[:, i] - xy[:, j], axis=-1))

    def min_target_distance(self) -> FloatArray:
        """(k,) m: the closest robot centre to a target centre in each frame, over the targets
        seen (NaN when none was): report.json's ``min_robot_target_distance`` is its minimum."""
        xy = self.robots[..., :2]
        gaps = np.linalg.norm(xy[:, :, None, :] - self.targets[:, None, :, :], axis=-1)
        return _nanmin(gaps.reshape(len(gaps), -1))

    def contact_distances(self) -> tuple[list[float], list[float]]:
        """The centre distances at which bodies touch, each value once, ascending: (robot–robot,
        r_i + r_j over the pairs; robot–target, r_i + the target's radius)."""
        body, target = self.robot_radii(), self.target_body_radii()
        i, j = np.triu_indices(len(body), k=1)
        pairs = body[i] + body[j]
        with_targets = (body[:, None] + target[None, :]).ravel()
        return _distinct(pairs), _distinct(with_targets)

    def save(self, path: Path) -> None:
        meta = {
            "scenario": self.scenario,
            "method": self.method,
            "d": self.d,
            "robot_ids": self.robot_ids,
        }
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {name: getattr(self, name) for name in _ARRAYS}
        for name in _OPTIONAL:
            if getattr(self, name) is not None:
                arrays[name] = np.asarray(getattr(self, name), dtype=np.float64)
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
            optional = {
                name: np.asarray(data[name], dtype=np.float64)
                for name in _OPTIONAL
                if name in data.files
            }
        return cls(
            scenario=str(meta["scenario"]),
            method=str(meta["method"]),
            d=float(meta["d"]),
            robot_ids=[str(r) for r in meta["robot_ids"]],
            **arrays,
            **optional,
        )


def _nanmin(values: FloatArray) -> FloatArray:
    """Row minima of (k, m) over the finite entries; NaN for a row without one."""
    finite = np.isfinite(values)
    out = np.where(finite, values, np.inf).min(axis=1, initial=np.inf)
    return np.where(finite.any(axis=1), out, np.nan)


def _distinct(values: FloatArray) -> list[float]:
    """The values once each (equal to 1e-9 m), ascending."""
    out: list[float] = []
    for v in sorted(float(x) for x in values):
        if not out or v - out[-1] > 1e-9:
            out.append(v)
    return out


class SceneFields(TypedDict):
    """The fields of a :class:`RunSeries` that come from its scenario file, not from the run."""

    body_radii: FloatArray
    target_radii: FloatArray
    arena: FloatArray | None
    obstacles: FloatArray | None


def scene_fields(scenario: Scenario) -> SceneFields:
    """``scenario``'s bodies' radii (robots and targets in file order), arena and obstacles, as
    a series holds them: ``RunSeries(..., **scene_fields(scenario))``, or the same keywords to
    :func:`from_trace`."""
    default = scenario.safety.target_radius
    target = [t.radius if t.radius is not None else default for t in scenario.targets]
    obstacles = [(o.center[0], o.center[1], o.radius) for o in scenario.obstacles]
    return SceneFields(
        body_radii=np.array([r.spec.body_radius for r in scenario.robots], dtype=np.float64),
        target_radii=np.array(target, dtype=np.float64),
        arena=None if scenario.arena is None else np.array(scenario.arena.bounds),
        obstacles=np.array(obstacles, dtype=np.float64).reshape(-1, 3) if obstacles else None,
    )


def velocity_norm(
    commands: FloatArray, radius: float = WAFFLE_PI.characteristic_radius
) -> FloatArray:
    """V_i = sqrt(v^2 + (R w)^2) for commands (..., 2)."""
    return np.hypot(commands[..., 0], radius * commands[..., 1])


def from_trace(
    trace: Trace,
    *,
    scenario: str,
    method: str,
    d: float,
    robot_ids: list[str],
    body_radii: FloatArray | None = None,
    target_radii: FloatArray | None = None,
    arena: FloatArray | None = None,
    obstacles: FloatArray | None = None,
) -> RunSeries:
    """The series of a lockstep run (``fleet eval``); the scene as :func:`scene_fields` gives
    it (``from_trace(trace, ..., **scene_fields(scenario))``), else the defaults."""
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
        body_radii=body_radii,
        target_radii=target_radii,
        arena=arena,
        obstacles=obstacles,
    )

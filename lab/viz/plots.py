"""The pictures of a run, from its :class:`~lab.eval.series.RunSeries` (PNG, 1800 x 1200 px).

The details are in docs/recording.md, "`lab/viz/plots.py`".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle
from matplotlib.typing import ColorType

from fleet.control.geometry import convex_hull, offset_curve
from fleet.control.types import FloatArray
from lab.eval.series import RunSeries

FIGSIZE = (18.0, 12.0)  # in
DPI = 100  # so every picture is exactly 1800 x 1200 px
SNAPSHOTS = 4  # instants at which the hull and the markers are drawn: start, 1/3, 2/3, end
TARGET_COLOR = "0.45"
RUN_COLORS = ("tab:blue", "tab:red")  # run A, run B in the overlaid time series
D_COLOR = "black"
GROWN_COLOR = "tab:green"  # the hull grown by d (rerun's world/safety)
ARENA_COLOR = "0.15"
OBSTACLE_COLOR = "saddlebrown"
ROBOT_PAIR_COLOR = "tab:purple"  # closest robot pair, and its contact distance
ROBOT_TARGET_COLOR = "tab:orange"  # closest robot to a target, and its contact distance
TIME_LABEL = "time [s]"


# --- numbers -------------------------------------------------------------------------------


def _finite(values: FloatArray) -> FloatArray:
    flat = np.asarray(values, dtype=np.float64).ravel()
    return flat[np.isfinite(flat)]


def _settled_error(series: RunSeries) -> float:
    """Mean e_A over the second half of the frames (NaN when none is finite)."""
    tail = _finite(series.e_A[len(series.e_A) // 2 :])
    return float(tail.mean()) if tail.size else math.nan


def _min_clearance(series: RunSeries) -> float:
    values = _finite(series.clearance)
    return float(values.min()) if values.size else math.nan


def _text(name: str) -> str:
    """A name (scenario, method, robot id, label) shown as is: ``$`` does not start mathtext."""
    return name.replace("$", r"\$")


def _fmt(value: float, unit: str, digits: int = 3) -> str:
    return f"{value:.{digits}f} {unit}" if math.isfinite(value) else "n/a"


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def _smallest(values: FloatArray) -> float:
    finite = _finite(values)
    return float(finite.min()) if finite.size else math.nan


def _summary_line(series: RunSeries) -> str:
    return (
        f"settled $e_A$ (mean, 2nd half) = {_fmt(_settled_error(series), 'rad', 4)}   "
        f"min clearance = {_fmt(_min_clearance(series), 'm')}   "
        f"closest robots {_fmt(_smallest(series.min_robot_distance()), 'm')}, "
        f"robot-target {_fmt(_smallest(series.min_target_distance()), 'm')}   (d = {series.d:g} m, "
        f"{_count(len(series.robot_ids), 'robot')}, {_count(series.targets.shape[1], 'target')}, "
        f"{_count(len(series.times), 'frame')})"
    )


def _snapshot_frames(n_frames: int) -> list[int]:
    """Frame indices of the snapshot instants (fewer when the run has fewer frames)."""
    if n_frames <= 0:
        return []
    picks = np.round(np.linspace(0, n_frames - 1, SNAPSHOTS)).astype(int)
    return sorted({int(k) for k in picks})


def _snapshot_alphas(count: int) -> list[float]:
    """Fading alpha: the earliest instant faintest, the last one opaque."""
    if count == 1:
        return [1.0]
    return [0.25 + 0.75 * j / (count - 1) for j in range(count)]


def _robot_colors(n_robots: int) -> list[ColorType]:
    cmap = colormaps["tab10" if n_robots <= 10 else "turbo"]
    if n_robots <= 10:
        return [cmap(i) for i in range(n_robots)]
    return [cmap(x) for x in np.linspace(0.05, 0.95, n_robots)]


def _spatial_limits(runs: Sequence[RunSeries]) -> tuple[tuple[float, float], tuple[float, float]]:
    """Limits that hold every finite robot and target position of ``runs``, with a margin."""
    xy = [
        np.concatenate([s.robots[..., :2].reshape(-1, 2), s.targets.reshape(-1, 2), _scene(s)])
        for s in runs
    ]
    points = np.concatenate(xy) if xy else np.empty((0, 2))
    points = points[np.isfinite(points).all(axis=1)]
    if not len(points):
        return (-1.0, 1.0), (-1.0, 1.0)
    lo, hi = points.min(axis=0), points.max(axis=0)
    margin = max(0.08 * float(np.max(hi - lo)), 0.5)
    return (
        (float(lo[0]) - margin, float(hi[0]) + margin),
        (float(lo[1]) - margin, float(hi[1]) + margin),
    )


def _scene(series: RunSeries) -> FloatArray:
    """Points (m, 2) that the spatial panel must show of the scene: the arena's corners and
    the obstacles' extremes."""
    points = []
    if series.arena is not None:
        x0, x1, y0, y1 = (float(v) for v in series.arena)
        points += [(x0, y0), (x1, y1)]
    if series.obstacles is not None:
        for x, y, r in series.obstacles.tolist():
            points += [(x - r, y - r), (x + r, y + r)]
    return np.asarray(points, dtype=np.float64).reshape(-1, 2)


# --- panels --------------------------------------------------------------------------------


def _draw_hull(
    ax: Axes, targets: FloatArray, alpha: float, label: str, d: float, grown_label: str | None
) -> None:
    """The convex hull of the finite ``targets`` (n_t, 2): polygon, segment or point, and the
    hull grown by ``d`` (the curve at distance d, rerun's ``world/safety``), dashed."""
    seen = targets[np.isfinite(targets).all(axis=1)]
    if not len(seen):
        return
    hull = convex_hull(seen.tolist())
    xs = [p[0] for p in hull] + [hull[0][0]]
    ys = [p[1] for p in hull] + [hull[0][1]]
    if len(hull) >= 3:
        ax.fill(xs, ys, color=TARGET_COLOR, alpha=0.08 * alpha, lw=0)
    ax.plot(xs, ys, color="black", alpha=alpha, lw=1.4, ls="-", label=label)
    if d > 0.0:
        grown = offset_curve(hull, d)
        ax.plot(
            [p[0] for p in grown],
            [p[1] for p in grown],
            color=GROWN_COLOR,
            alpha=alpha,
            lw=1.0,
            ls="--",
            label=grown_label,
        )


def _draw_scene(ax: Axes, series: RunSeries) -> None:
    """The arena's walls and the obstacles (discs of their radius), when the run had them."""
    if series.arena is not None:
        x0, x1, y0, y1 = (float(v) for v in series.arena)
        wall = Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec=ARENA_COLOR, lw=2.5)
        ax.add_patch(wall)
        ax.plot([], [], color=ARENA_COLOR, lw=2.5, label="arena")  # its legend entry
    if series.obstacles is not None and len(series.obstacles):
        for x, y, r in series.obstacles.tolist():
            ax.add_patch(Circle((x, y), r, color=OBSTACLE_COLOR, alpha=0.6, lw=0))
        ax.plot(
            [], [], ls="none", marker="o", ms=9, color=OBSTACLE_COLOR, alpha=0.6, label="obstacles"
        )


def _draw_bodies(
    ax: Axes, centers: FloatArray, radii: FloatArray, color: ColorType, alpha: float
) -> None:
    """Contact circles: a body's outline, of its own radius, at each finite centre (n, 2)."""
    for (x, y), r in zip(centers.tolist(), radii.tolist(), strict=True):
        if math.isfinite(x) and math.isfinite(y):
            ax.add_patch(Circle((x, y), r, fill=False, ec=color, lw=1.0, alpha=alpha))


def _heading_segments(poses: FloatArray, length: float) -> tuple[list[float], list[float]]:
    """NaN-separated short segments from each pose (n, 3) along its yaw, for one plot call."""
    xs: list[float] = []
    ys: list[float] = []
    for x, y, yaw in poses.tolist():
        xs += [x, x + length * math.cos(yaw), math.nan]
        ys += [y, y + length * math.sin(yaw), math.nan]
    return xs, ys


def _draw_space(
    ax: Axes,
    series: RunSeries,
    title: str,
    limits: tuple[tuple[float, float], tuple[float, float]],
    *,
    fixed: bool,
) -> None:
    """Trajectories of robots (coloured, by id) and targets (grey); at the snapshots, the hull,
    the hull grown by d, and the bodies' contact circles; the arena and obstacles, if any.

    ``fixed``: keep ``limits`` exactly (panels to be compared) and put the legend outside, on
    the right; otherwise widen the limits to fill the panel and let the legend find room inside.
    """
    (x0, x1), (y0, y1) = limits
    arrow = 0.025 * max(x1 - x0, y1 - y0)
    frames = _snapshot_frames(len(series.times))
    alphas = _snapshot_alphas(len(frames))
    target_body = series.target_body_radii()

    _draw_scene(ax, series)
    for t in range(series.targets.shape[1]):
        path = series.targets[:, t]
        ax.plot(
            path[:, 0],
            path[:, 1],
            color=TARGET_COLOR,
            lw=1.0,
            ls="--",
            label="targets" if t == 0 else None,
        )
    for j, (k, alpha) in enumerate(zip(frames, alphas, strict=True)):
        grown = f"hull grown by d = {series.d:g} m" if j == len(frames) - 1 else None
        _draw_hull(
            ax, series.targets[k], alpha, f"hull, t = {series.times[k]:.1f} s", series.d, grown
        )
        seen = series.targets[k][np.isfinite(series.targets[k]).all(axis=1)]
        ax.plot(
            seen[:, 0], seen[:, 1], ls="none", marker="s", ms=6, color=TARGET_COLOR, alpha=alpha
        )
        _draw_bodies(ax, series.targets[k], target_body, TARGET_COLOR, alpha)
    _draw_robots(ax, series, frames, alphas, arrow)
    if fixed:
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal", adjustable="box")
    else:  # fixed limits and adjustable data limits do not mix: let autoscaling widen them
        ax.margins(0.06)
        ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    if fixed:
        _legend(ax, tall=14, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    else:
        _legend(ax, tall=14, loc="best")


def _draw_robots(
    ax: Axes, series: RunSeries, frames: Sequence[int], alphas: Sequence[float], arrow: float
) -> None:
    """:func:`_draw_space`'s robots: each one's path, its pose, heading and body at the
    ``frames`` (with their ``alphas``), and its id at its end."""
    colors = _robot_colors(len(series.robot_ids))
    single = len(series.times) == 1
    body = series.robot_radii()
    for i, (rid, color) in enumerate(zip(series.robot_ids, colors, strict=True)):
        path = series.robots[:, i]
        ax.plot(
            path[:, 0],
            path[:, 1],
            color=color,
            lw=1.8,
            label=_text(rid),
            marker="o" if single else None,
        )
        for k, alpha in zip(frames, alphas, strict=True):
            ax.plot(
                path[k, 0],
                path[k, 1],
                ls="none",
                marker="o",
                ms=8,
                mfc=color,
                mec="black",
                mew=0.6,
                alpha=alpha,
            )
            hx, hy = _heading_segments(path[k : k + 1], arrow)
            ax.plot(hx, hy, color=color, lw=2.0, alpha=alpha)
            _draw_bodies(ax, path[k : k + 1, :2], body[i : i + 1], color, alpha)
        end = path[-1]
        if np.isfinite(end[:2]).all():
            ax.annotate(
                _text(rid),
                (float(end[0]), float(end[1])),
                xytext=(6, 6),
                textcoords="offset points",
                color=color,
                fontsize=11,
                fontweight="bold",
            )


def _line(
    ax: Axes,
    times: FloatArray,
    values: FloatArray,
    color: ColorType,
    label: str | None,
    *,
    ls: str = "-",
    lw: float = 1.5,
) -> None:
    """One time series; a lone frame is drawn as a marker so that it stays visible."""
    ax.plot(
        times,
        values,
        color=color,
        ls=ls,
        lw=lw,
        label=label,
        marker="o" if len(times) == 1 else None,
    )


def _style_time_axis(
    ax: Axes, ylabel: str, title: str, *, xlabel: bool = True, team: bool = False
) -> None:
    """Labels, grid and legend.

    ``xlabel=False`` for a panel that shares the time axis below; ``team`` for a legend of one
    short entry per robot, laid out wide rather than tall so that it leaves the lines visible.
    """
    ax.set_ylabel(ylabel)
    ax.set_title(title, loc="left", fontsize=11)
    if xlabel:
        ax.set_xlabel(TIME_LABEL)
    else:  # a panel above another one on the same time axis
        ax.tick_params(labelbottom=False)
    ax.grid(True, alpha=0.3)
    _legend(ax, tall=3 if team else 99, wide=team, loc="best")


def _legend(
    ax: Axes,
    *,
    tall: int,
    wide: bool = False,
    loc: Literal["best", "upper left"],
    bbox_to_anchor: tuple[float, float] | None = None,
) -> None:
    """The legend of the labelled artists, if any: one column up to ``tall`` entries, then
    two, or with ``wide`` two rows of up to 6 columns."""
    entries = len(ax.get_legend_handles_labels()[0])
    if not entries:
        return
    ncols = 1 if entries <= tall else (min(6, math.ceil(entries / 2)) if wide else 2)
    ax.legend(loc=loc, bbox_to_anchor=bbox_to_anchor, fontsize=9, framealpha=0.85, ncols=ncols)


def _draw_angle_error(ax: Axes, series: RunSeries, color: ColorType, label: str | None) -> None:
    """e_A solid, e_Amax dashed, in ``color``; the legend names the run, or else the two."""
    _line(ax, series.times, series.e_A, color, label or "$e_A$")
    _line(
        ax, series.times, series.e_Amax, color, None if label else "$e_{A,\\max}$", ls="--", lw=1.0
    )


def _draw_d(ax: Axes, runs: Sequence[RunSeries]) -> None:
    """A horizontal line at each run's safety distance d (one line when they agree)."""
    for d in sorted({s.d for s in runs}):
        ax.axhline(d, color=D_COLOR, ls=":", lw=1.5, label=f"d = {d:g} m")


def _draw_contacts(ax: Axes, series: RunSeries) -> None:
    """The closest robot pair and the closest robot-target pair of each frame (centre
    distances), each against the distances at which their bodies touch: 2 x the body radius
    and body + target radius (one line per distinct value when the radii differ)."""
    robot_pairs, robot_targets = series.contact_distances()
    for values, distances, color, style, what in (
        (series.min_robot_distance(), robot_pairs, ROBOT_PAIR_COLOR, ":", "robot-robot"),
        (series.min_target_distance(), robot_targets, ROBOT_TARGET_COLOR, "--", "robot-target"),
    ):
        if not _finite(values).size:
            continue
        _line(
            ax, series.times, values, color, f"closest {what}, min {_fmt(_smallest(values), 'm')}"
        )
        for j, contact in enumerate(distances):
            label = f"{what} contact, {contact:.3g} m" if j == 0 else None
            ax.axhline(contact, color=color, ls=style, lw=1.5, label=label)


def _mean_over_robots(values: FloatArray) -> FloatArray:
    return values.mean(axis=1) if values.shape[1] else np.full(len(values), math.nan)


def _min_over_robots(values: FloatArray) -> FloatArray:
    return values.min(axis=1) if values.shape[1] else np.full(len(values), math.nan)


def _save(fig: Figure, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    try:
        fig.savefig(path, dpi=DPI, format="png")
    finally:
        fig.clear()


def _new_figure() -> Figure:
    return Figure(figsize=FIGSIZE, dpi=DPI, layout="constrained")


# --- figures -------------------------------------------------------------------------------


def summary_figure(series: RunSeries, path: Path) -> None:
    """Write the summary picture of one run to ``path`` (PNG, 1800 x 1200 px): see
    :func:`draw_summary`."""
    _save(draw_summary(series), path)


def draw_summary(series: RunSeries) -> Figure:
    """The summary figure of one run, not yet saved.

    (a) trajectories; at four instants the hull, the hull grown by d, markers and contact
    circles; the arena and obstacles; (b) e_A and e_Amax; (c) a_rot; (d) V_i per robot;
    (e) clearance of each robot to the target hull, against d; (f) the closest robot-robot
    and robot-target distances, against their contact distances.
    """
    fig = _new_figure()
    grid = fig.add_gridspec(5, 2, width_ratios=(1.15, 1.0))
    space = fig.add_subplot(grid[:, 0])
    _draw_space(
        space,
        series,
        "(a) trajectories, target hull at 4 instants",
        _spatial_limits([series]),
        fixed=False,
    )
    ax_e = fig.add_subplot(grid[0, 1])
    ax_rot, ax_v, ax_c, ax_f = (fig.add_subplot(grid[r, 1], sharex=ax_e) for r in (1, 2, 3, 4))
    colors = _robot_colors(len(series.robot_ids))

    _draw_angle_error(ax_e, series, RUN_COLORS[0], None)
    _style_time_axis(ax_e, "angular error [rad]", "(b) angular error $e_A$ (eq. 28)", xlabel=False)
    _line(ax_rot, series.times, series.a_rot, RUN_COLORS[0], None)
    _style_time_axis(
        ax_rot, "$a_{rot}$ [rad]", "(c) optimal rotation angle $a_{rot}$ (eq. 8)", xlabel=False
    )
    for i, (rid, color) in enumerate(zip(series.robot_ids, colors, strict=True)):
        _line(ax_v, series.times, series.V[:, i], color, _text(rid))
        _line(ax_c, series.times, series.clearance[:, i], color, _text(rid))
    _style_time_axis(ax_v, "$V_i$ [m/s]", "(d) velocity norms $V_i$", xlabel=False, team=True)
    _draw_d(ax_c, [series])
    _style_time_axis(
        ax_c,
        "clearance [m]",
        "(e) distance of each robot to the target hull",
        xlabel=False,
        team=True,
    )
    _draw_contacts(ax_f, series)
    _style_time_axis(
        ax_f, "distance [m]", "(f) closest robot pair and robot-target pair, against contact"
    )

    title = f"{_text(series.scenario)}   method: {_text(series.method)}"
    fig.suptitle(f"{title}\n{_summary_line(series)}", fontsize=14)
    return fig


def _run_labels(a: RunSeries, b: RunSeries, labels: tuple[str, str] | None) -> tuple[str, str]:
    if labels is not None:
        return labels
    la, lb = f"{a.scenario} {a.method}", f"{b.scenario} {b.method}"
    return (f"{la} (A)", f"{lb} (B)") if la == lb else (la, lb)


def compare_figure(
    a: RunSeries, b: RunSeries, path: Path, labels: tuple[str, str] | None = None
) -> None:
    """Write a picture of two runs overlaid to ``path`` (PNG, 1800 x 1200 px).

    Top: each run's trajectories on the same limits. Bottom, both runs in their colours:
    e_A (e_Amax dashed), a_rot, V averaged over the robots, and the smallest clearance over
    the robots against d. ``labels`` name the runs (default: scenario and method of each).
    """
    runs = (a, b)
    names = tuple(_text(name) for name in _run_labels(a, b, labels))
    fig = _new_figure()
    # Two subfigures, so that the legends beside the spatial panels leave the columns of the
    # time series alone.
    rows = fig.add_gridspec(2, 1, height_ratios=(1.6, 1.0))
    top, bottom = fig.add_subfigure(rows[0]), fig.add_subfigure(rows[1])
    limits = _spatial_limits(runs)
    for j, (run, name) in enumerate(zip(runs, names, strict=True)):
        ax = top.add_subplot(1, 2, j + 1)
        _draw_space(ax, run, f"({'AB'[j]}) {name}", limits, fixed=True)
    ax_e, ax_rot, ax_v, ax_c = (bottom.add_subplot(1, 4, c + 1) for c in range(4))
    for run, name, color in zip(runs, names, RUN_COLORS, strict=True):
        _draw_angle_error(ax_e, run, color, name)
        _line(ax_rot, run.times, run.a_rot, color, name)
        _line(ax_v, run.times, _mean_over_robots(run.V), color, name)
        _line(ax_c, run.times, _min_over_robots(run.clearance), color, name)
    _draw_d(ax_c, runs)
    _style_time_axis(ax_e, "angular error [rad]", "angular error $e_A$, $e_{A,\\max}$ dashed")
    _style_time_axis(ax_rot, "$a_{rot}$ [rad]", "optimal rotation angle $a_{rot}$")
    _style_time_axis(ax_v, "mean $V_i$ [m/s]", "velocity norm, mean over robots")
    _style_time_axis(ax_c, "min clearance [m]", "closest robot to the target hull")

    lines = "\n".join(f"({'AB'[j]}) {_summary_line(r)}" for j, r in enumerate(runs))
    fig.suptitle(f"{names[0]}  vs  {names[1]}\n{lines}", fontsize=13)
    _save(fig, path)

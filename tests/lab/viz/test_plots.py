"""The run pictures: PNG files of exactly 1800 x 1200 px that show what the series holds."""

from __future__ import annotations

import functools
import gc
import json
import math
import struct
from pathlib import Path

import numpy as np
import pytest
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.image import imread
from matplotlib.patches import Circle, Rectangle
from numpy.typing import NDArray

from lab.eval.series import _ARRAYS, RunSeries, velocity_norm
from lab.viz.plots import _run_labels, compare_figure, draw_summary, summary_figure

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
SIZE = (1800, 1200)  # width, height in px


def _circling(
    n_frames: int = 100, n_robots: int = 3, n_targets: int = 4, method: str = "hull"
) -> RunSeries:
    """``n_robots`` circling a group of ``n_targets`` that drifts along x."""
    times = np.linspace(0.0, 10.0, n_frames)
    drift = 0.1 * times
    ring = np.linspace(0.0, 2 * math.pi, n_targets, endpoint=False)
    targets = np.empty((n_frames, n_targets, 2))
    targets[..., 0] = drift[:, None] + 0.5 * np.cos(ring)[None, :]
    targets[..., 1] = 0.5 * np.sin(ring)[None, :]
    phase = 0.3 * times[:, None] + np.linspace(0.0, 2 * math.pi, n_robots, endpoint=False)
    robots = np.empty((n_frames, n_robots, 3))
    robots[..., 0] = drift[:, None] + 2.0 * np.cos(phase)
    robots[..., 1] = 2.0 * np.sin(phase)
    robots[..., 2] = phase + math.pi / 2
    commands = np.empty((n_frames, n_robots, 2))
    commands[..., 0] = 0.6
    commands[..., 1] = 0.3
    e_A = 0.2 * np.exp(-times)
    return RunSeries(
        scenario="circling",
        method=method,
        d=1.5,
        robot_ids=[f"r{i + 1}" for i in range(n_robots)],
        times=times,
        robots=robots,
        targets=targets,
        commands=commands,
        e_A=e_A,
        e_Amax=2.0 * e_A,
        a_rot=0.3 * times,
        clearance=np.full((n_frames, n_robots), 1.5) + 0.1 * np.sin(phase),
        V=velocity_norm(commands),
    )


def _with_nan_targets(series: RunSeries) -> RunSeries:
    """Targets unseen (NaN) so that the four snapshot hulls are a segment, nothing, a point and
    a polygon; in the unseen frame the clearance is NaN too. A ``$`` in the names, drawn as is
    (unescaped, it would start mathtext and fail to parse)."""
    targets = series.targets.copy()
    clearance = series.clearance.copy()
    snapshots = np.round(np.linspace(0, len(targets) - 1, 4)).astype(int)
    targets[: snapshots[1], :2] = np.nan  # two targets seen: a segment
    targets[snapshots[1]] = np.nan  # none seen
    clearance[snapshots[1]] = np.nan
    targets[snapshots[2], 1:] = np.nan  # one seen: a point
    ids = ["r$1", *series.robot_ids[1:]]
    return series._replace(
        scenario="odd $name", robot_ids=ids, targets=targets, clearance=clearance
    )


def _png_size(path: Path) -> tuple[int, int]:
    """Width and height from the IHDR chunk, after checking the PNG signature."""
    head = path.read_bytes()[:24]
    assert head[:8] == PNG_MAGIC, f"{path} is not a PNG"
    assert head[12:16] == b"IHDR"
    width, height = struct.unpack(">II", head[16:24])
    return int(width), int(height)


@functools.cache  # a picture is decoded once, even when two tests look at it
def _pixels(path: Path) -> NDArray[np.float32]:
    """The checked picture in ``path`` as (height, width, channels) floats in [0, 1]."""
    assert _png_size(path) == SIZE
    image = np.asarray(imread(path), dtype=np.float32)
    assert image.shape[:2] == (SIZE[1], SIZE[0])
    assert image[..., :3].std() > 0.05, "the picture is (nearly) blank"
    return image


def _far_out(series: RunSeries) -> RunSeries:
    """``series`` with its first robot taken 36 m away for the second half of the run."""
    robots = series.robots.copy()
    robots[len(robots) // 2 :, 0, :2] += (30.0, -20.0)
    return series._replace(robots=robots)


LONE = _circling(n_frames=1, n_robots=1, n_targets=1)
CROWD = _with_nan_targets(_circling(n_frames=60, n_robots=5, method="center"))


@pytest.fixture(scope="module")
def drawn(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The summary of the 3-robot run, and a comparison of runs of different lengths and teams
    (a lone robot in a single frame against 5 robots with unseen targets), drawn once for the
    tests that use them: each picture takes most of a second."""
    out = tmp_path_factory.mktemp("plots")
    paths = {"summary": out / "sub" / "summary.png", "compare": out / "compare.png"}
    summary_figure(_circling(), paths["summary"])
    compare_figure(LONE, CROWD, paths["compare"], labels=("lone", "crowd"))
    return paths


def test_pictures_are_drawn_pngs_of_1800_by_1200(drawn: dict[str, Path]) -> None:
    for path in drawn.values():
        _pixels(path)


@pytest.mark.parametrize(
    "series",
    [pytest.param(LONE, id="1-robot-1-frame"), pytest.param(CROWD, id="nan-targets")],
)
def test_summary_of_degenerate_runs(series: RunSeries, tmp_path: Path) -> None:
    path = tmp_path / "summary.png"
    summary_figure(series, path)
    _pixels(path)


def _live_figures() -> int:
    gc.collect()
    return sum(isinstance(o, Figure) for o in gc.get_objects())


def test_a_robot_far_out_changes_the_picture(drawn: dict[str, Path], tmp_path: Path) -> None:
    """What is drawn follows the series: moving one robot away redraws the spatial panels.

    And the figures do not outlive the calls (no pyplot registry, nothing kept).
    """
    figures = _live_figures()
    summary_figure(_far_out(_circling()), tmp_path / "summary.png")
    compare_figure(LONE, _far_out(CROWD), tmp_path / "compare.png", labels=("lone", "crowd"))
    assert _live_figures() <= figures
    for name, before in drawn.items():
        after = tmp_path / f"{name}.png"
        changed = np.abs(_pixels(before) - _pixels(after)).max(axis=-1) > 0.1
        assert changed.mean() > 0.01, f"{name}: only {changed.mean():.2%} of the pixels changed"


def test_run_labels() -> None:
    hull, center = _circling(method="hull"), _circling(method="center")
    assert _run_labels(hull, center, None) == ("circling hull", "circling center")
    assert _run_labels(hull, hull, None) == ("circling hull (A)", "circling hull (B)")
    assert _run_labels(hull, center, ("mine", "theirs")) == ("mine", "theirs")


# -- the safety scene and the closest distances (issue 11) -----------------------------------

ARENA = np.array([-3.0, 3.5, -2.8, 2.8])
OBSTACLES = np.array([[2.6, 2.4, 0.15], [-2.5, -2.3, 0.3]])


def _in_a_room(series: RunSeries) -> RunSeries:
    """``series`` in an arena with two obstacles, burger-sized robots and targets of 0.3 m."""
    n_r, n_t = len(series.robot_ids), series.targets.shape[1]
    return series._replace(
        body_radii=np.full(n_r, 0.105),
        target_radii=np.full(n_t, 0.3),
        arena=ARENA,
        obstacles=OBSTACLES,
    )


def _closest(series: RunSeries) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The closest robot pair and robot-target pair of each frame, by brute force."""
    pairs, targets = [], []
    for k in range(len(series.times)):
        xy = series.robots[k, :, :2]
        pairs.append(
            min(
                (math.dist(xy[i], xy[j]) for i in range(len(xy)) for j in range(i)),
                default=math.nan,
            )
        )
        seen = [t for t in series.targets[k] if np.isfinite(t).all()]
        targets.append(min((math.dist(r, t) for r in xy for t in seen), default=math.nan))
    return np.array(pairs), np.array(targets)


@pytest.mark.parametrize(
    "series",
    [
        pytest.param(_circling(), id="circling"),
        pytest.param(CROWD, id="nan-targets"),
        pytest.param(LONE, id="1-robot-1-frame"),
    ],
)
def test_the_closest_distances_of_a_series(series: RunSeries) -> None:
    pairs, targets = _closest(series)
    np.testing.assert_allclose(series.min_robot_distance(), pairs, rtol=1e-12)
    np.testing.assert_allclose(series.min_target_distance(), targets, rtol=1e-12)


def test_contact_distances_follow_the_bodies_radii() -> None:
    assert _circling().contact_distances() == ([0.44], [0.44])  # the defaults: 2 x 0.22
    room = _in_a_room(_circling())
    robots, targets = room.contact_distances()
    assert robots == pytest.approx([0.21])
    assert targets == pytest.approx([0.405])
    mixed = room._replace(body_radii=np.array([0.105, 0.22, 0.22]))
    robots, targets = mixed.contact_distances()
    assert robots == pytest.approx([0.325, 0.44])
    assert targets == pytest.approx([0.405, 0.52])


def test_series_npz_round_trips_the_scene_and_old_files_still_load(tmp_path: Path) -> None:
    room = _in_a_room(_circling())
    room.save(tmp_path / "new.npz")
    again = RunSeries.load(tmp_path / "new.npz")
    for name in ("body_radii", "target_radii", "arena", "obstacles", "robots", "clearance"):
        np.testing.assert_array_equal(getattr(again, name), getattr(room, name), err_msg=name)
    # A file as written before the scene existed: the meta and the nine arrays, nothing else.
    old = _circling()
    meta = {"scenario": old.scenario, "method": old.method, "d": old.d, "robot_ids": old.robot_ids}
    arrays = {name: getattr(old, name) for name in _ARRAYS}
    with (tmp_path / "old.npz").open("wb") as f:
        np.savez_compressed(f, meta=np.array(json.dumps(meta)), **arrays)
    loaded = RunSeries.load(tmp_path / "old.npz")
    assert (loaded.body_radii, loaded.target_radii, loaded.arena, loaded.obstacles) == (
        None,
        None,
        None,
        None,
    )
    assert loaded.robot_radii().tolist() == [0.22] * 3
    assert loaded.target_body_radii().tolist() == [0.22] * 4
    np.testing.assert_allclose(loaded.min_robot_distance(), _closest(old)[0], rtol=1e-12)
    summary_figure(loaded, tmp_path / "old.png")
    _pixels(tmp_path / "old.png")


def _panel(fig: Figure, prefix: str) -> Axes:
    (ax,) = [a for a in fig.axes if a.get_title(loc="left").startswith(prefix)] or [
        a for a in fig.axes if a.get_title().startswith(prefix)
    ]
    return ax


def test_the_summary_has_the_closest_distances_against_contact_and_the_scene() -> None:
    """Panel (f) draws each frame's closest robot pair and robot-target pair, and horizontal
    lines at their contact distances; panel (a) the arena's walls, the obstacles, the hull
    grown by d and a contact circle of each body at each snapshot."""
    room = _in_a_room(_circling())
    fig = draw_summary(room)
    try:
        close = _panel(fig, "(f)")
        lines = {str(line.get_label()): line for line in close.get_lines()}
        pairs = next(v for k, v in lines.items() if k.startswith("closest robot-robot"))
        np.testing.assert_allclose(np.asarray(pairs.get_ydata()), room.min_robot_distance())
        near = next(v for k, v in lines.items() if k.startswith("closest robot-target"))
        np.testing.assert_allclose(np.asarray(near.get_ydata()), room.min_target_distance())
        flat = {
            round(float(np.asarray(line.get_ydata())[0]), 9)
            for line in close.get_lines()
            if len(set(np.asarray(line.get_ydata()).tolist())) == 1
        }
        assert flat == {0.21, 0.405}

        space = _panel(fig, "(a)")
        walls = [p for p in space.patches if isinstance(p, Rectangle)]
        assert len(walls) == 1
        (x0, y0), (x1, y1) = walls[0].get_bbox().get_points()
        assert [x0, x1, y0, y1] == pytest.approx(ARENA.tolist())
        circles = [p for p in space.patches if isinstance(p, Circle)]
        filled = sorted((c.center, c.radius) for c in circles if c.get_fill())
        assert [(tuple(c), r) for c, r in filled] == sorted(
            ((x, y), r) for x, y, r in OBSTACLES.tolist()
        )
        outlines = sorted(round(c.radius, 9) for c in circles if not c.get_fill())
        snapshots = 4
        assert outlines == [0.105] * (3 * snapshots) + [0.3] * (4 * snapshots)
        labels = [str(line.get_label()) for line in space.get_lines()]
        assert "hull grown by d = 1.5 m" in labels
        assert "arena" in labels
        assert "obstacles" in labels
    finally:
        fig.clear()

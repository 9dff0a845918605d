"""The run pictures: PNG files of exactly 1800 x 1200 px that show what the series holds."""

from __future__ import annotations

import functools
import gc
import math
import struct
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.image import imread
from numpy.typing import NDArray

from fleet.eval.series import RunSeries, velocity_norm
from fleet.viz.plots import _run_labels, compare_figure, summary_figure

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

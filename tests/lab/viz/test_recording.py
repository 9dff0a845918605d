"""lab.viz.recording: what a RunLogger writes, lockstep and through ``fleet record``'s feed,
read back from the .rrd; the progress line."""

from __future__ import annotations

import io
import itertools
import math
from collections import defaultdict
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pytest
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

from fleet.config.loader import decode_scenario
from fleet.config.schema import Scenario, Team
from fleet.control.agent import StepResult, step_numbers
from fleet.control.formation import reference_positions
from fleet.control.geometry import convex_hull, distance_to_hull
from fleet.wire import keys
from fleet.wire.messages import Body, Frame, Telemetry, encode
from lab.eval.evaluate import Evaluation, evaluate
from lab.eval.metrics import FrameMeter
from lab.eval.series import from_trace, scene_fields
from lab.live.progress import Progress
from lab.live.recorder import _Feed
from lab.viz.recording import (
    RunLogger,
    blueprint,
    entity_paths,
    log_trace,
    open_recording,
    scene_paths,
)
from tests import rrd

SCENARIO = """
name = "rec-test"
duration = 2.0
rate = 20.0
[control]
d = 1.0
[[robots]]
id = "a"
pose = [2.5, 0.0, 0.0]
[[robots]]
id = "b"
pose = [-2.5, 0.5, 3.0]
[[robots]]
id = "c"
pose = [0.0, -2.5, 1.5]
[[targets]]
id = "t1"
path = [[0.0, -0.3, 0.0], [2.0, 0.1, 0.0]]
[[targets]]
id = "t2"
path = [[0.0, 0.3, 0.2], [2.0, 0.5, 0.2]]
"""


def _rows(path: Path) -> dict[str, dict[str, list[tuple[int, object]]]]:
    """entity -> component -> [(frame, cell)] for the non-null cells of temporal chunks."""
    out: dict[str, dict[str, list[tuple[int, object]]]] = defaultdict(lambda: defaultdict(list))
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        if "frame" not in batch.schema.names:
            continue
        frames = batch.column("frame").to_pylist()
        for name in batch.schema.names:
            if ":" not in name:
                continue
            for seq, cell in zip(frames, batch.column(name).to_pylist(), strict=True):
                if cell is not None:
                    out[chunk.entity_path.lstrip("/")][name].append((seq, cell))
    return out


def test_a_lockstep_recording_has_every_entity_every_frame_and_the_reports_means(
    tmp_path: Path,
) -> None:
    scenario = decode_scenario(SCENARIO, "rec.toml", [])
    evaluation = evaluate(scenario)
    ids = [r.id for r in scenario.robots]
    out = tmp_path / "run.rrd"
    rec = open_recording(scenario.name, ids, out=out)
    log_trace(RunLogger(rec, ids, d=1.0, d0=1.0, flush_every=7), evaluation.trace)
    rec.disconnect()

    rows = _rows(out)
    assert set(entity_paths(ids)) - {f"robots/{r}/status" for r in ids} <= set(rows)
    assert all(f"robots/{r}/status" in rows for r in ids)  # logged once: "ok"
    assert [seq for seq, _ in rows["world/robots"]["Points2D:positions"]] == list(range(40))
    e_g = [cell[0] for _, cell in rows["robots/b/e_g"]["Scalars:scalars"]]  # type: ignore[index]
    assert len(e_g) == 40
    assert np.mean(e_g) == pytest.approx(evaluation.report.per_robot["b"].e_g, rel=1e-12)
    v = [cell[0] for _, cell in rows["robots/a/cmd/v"]["Scalars:scalars"]]  # type: ignore[index]
    assert v == pytest.approx(evaluation.trace.commands[:, 0, 0].tolist())
    assert len(RrdReader(out).blueprints()) == 1


def test_a_frame_without_every_robot_gets_no_metrics_and_status_is_logged_on_change(
    tmp_path: Path,
) -> None:
    out = tmp_path / "partial.rrd"
    rec = open_recording("partial", ["a", "b"], out=out)
    logger = RunLogger(rec, ["a", "b"], d=1.0, d0=1.0)
    targets = np.array([[0.0, 0.0], [0.5, 0.0]])
    full = np.array([[2.0, 0.0, 0.0], [-2.0, 0.0, 0.0]])
    missing = np.array([[2.0, 0.0, 0.0], [math.nan, math.nan, math.nan]])
    for seq, robots in enumerate([full, missing, full]):
        logger.frame(seq, seq * 0.1, robots, targets)
        for state in ("ok", "stale"):
            logger.status("a", state, seq, seq * 0.1)
    logger.status("a", "stale")  # unchanged: not logged again
    logger.flush(final=True)
    rec.disconnect()

    rows = _rows(out)
    assert [s for s, _ in rows["robots/a/e_g"]["Scalars:scalars"]] == [0, 2]
    positions = dict(rows["world/robots"]["Points2D:positions"])
    assert len(positions[1]) == 1  # type: ignore[arg-type]
    assert dict(rows["world/robots"]["Points2D:labels"])[1] == ["a"]
    texts = [cell[0] for _, cell in rows["robots/a/status"]["TextLog:text"]]  # type: ignore[index]
    assert texts == ["ok", "stale"] * 3


def test_every_entity_path_is_documented() -> None:
    text = (Path(__file__).parents[3] / "docs" / "recording.md").read_text()
    for path in entity_paths(["{id}"]):
        assert f"`{path}`" in text, path


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_rewrites_one_line_on_a_terminal_and_is_silent_elsewhere() -> None:
    tty = _Tty()
    progress = Progress(tty, every=0.0)
    progress.update("frame 1")
    progress.update("frame 22")
    progress.done()
    assert tty.getvalue() == "\rframe 1\rframe 22\r        \r"
    pipe = io.StringIO()
    quiet = Progress(pipe, every=0.0)
    quiet.update("frame 1")
    quiet.done()
    assert pipe.getvalue() == ""


# -- the safety filter's scene and numbers (issue 11) ----------------------------------------

SCENARIOS = Path(__file__).parents[3] / "deploy" / "scenarios"
POST = 'obstacles=[{id = "post", center = [-1.0, 0.55], radius = 0.2}]'  # in r1's way
ROOM_TARGET_RADII = {"t1": 0.25, "t2": 0.3, "t3": 0.25}
SAFETY = ("active", "dv", "dw")


class Room(NamedTuple):
    scenario: Scenario
    evaluation: Evaluation
    rrd: Path  # its lockstep recording


def _room_scenario() -> Scenario:
    """lab-room (the paper's room as [arena]) for 2 s, with a post in r1's way, targets of
    radius 0.25 m but t2 of 0.3 m: every radius differs from the robots' 0.22 m."""
    text = (SCENARIOS / "lab-room.toml").read_text()
    assert text.count('id = "t2"\n') == 1
    text = text.replace('id = "t2"\n', 'id = "t2"\nradius = 0.3\n')
    overrides = ["duration=2", "safety.target_radius=0.25", POST]
    return decode_scenario(text, "lab-room.toml", overrides)


@pytest.fixture(scope="module")
def room(tmp_path_factory: pytest.TempPathFactory) -> Room:
    scenario = _room_scenario()
    evaluation = evaluate(scenario)
    out = tmp_path_factory.mktemp("room") / "run.rrd"
    rec = open_recording(scenario.name, [r.id for r in scenario.robots], out=out)
    log_trace(RunLogger.of(rec, scenario, flush_every=30), evaluation.trace)
    rec.disconnect()
    return Room(scenario, evaluation, out)


def _safety_of(evaluation: Evaluation, k: int, name: str) -> list[float]:
    """Robot k's ``safety_{name}`` of every step, as the recording logs it (a float)."""
    return [float(getattr(steps[k], f"safety_{name}")) for steps in evaluation.trace.steps]


def test_the_premise_the_filter_corrects_r1_in_the_room(room: Room) -> None:
    dv = _safety_of(room.evaluation, 0, "dv")
    active = _safety_of(room.evaluation, 0, "active")
    assert max(abs(v) for v in dv) > 0.05
    assert set(active) == {0.0, 1.0}


def test_a_lockstep_recording_has_the_filters_corrections_at_each_frame(room: Room) -> None:
    n = len(room.evaluation.trace.times)
    for k, robot in enumerate(r.id for r in room.scenario.robots):
        for name in SAFETY:
            frames, values = rrd.scalar_series(room.rrd, f"robots/{robot}/safety/{name}")
            assert frames.tolist() == list(range(n)), (robot, name)
            assert values.tolist() == _safety_of(room.evaluation, k, name), (robot, name)


def test_a_lockstep_recording_has_the_arena_and_the_obstacles_once_static(room: Room) -> None:
    ids = [r.id for r in room.scenario.robots]
    team = Team.of(room.scenario)
    assert rrd.entity_paths(room.rrd) == set(entity_paths(ids, team))
    assert rrd.entity_paths(room.rrd, timed=True) == set(entity_paths(ids))
    assert scene_paths(team) == ["world/arena", "world/obstacles"]
    x0, x1, y0, y1 = -1.98, 1.98, -1.625, 1.625  # the file's [arena]
    assert room.scenario.arena is not None
    assert room.scenario.arena.bounds == (x0, x1, y0, y1)
    arena = rrd.static_cells(room.rrd, "world/arena")
    (strip,) = arena["LineStrips2D:strips"]
    corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)]
    assert np.asarray(strip) == pytest.approx(np.asarray(corners), abs=1e-6)  # float32
    obstacles = rrd.static_cells(room.rrd, "world/obstacles")
    assert obstacles["Points2D:labels"] == ["post"]
    assert obstacles["Points2D:positions"] == [pytest.approx([-1.0, 0.55], abs=1e-6)]
    assert obstacles["Points2D:radii"] == [pytest.approx(0.2, abs=1e-6)]
    for entity in ("world/arena", "world/obstacles"):  # static only: no row on a timeline
        assert not list(rrd._batches(room.rrd, entity)), entity


def test_each_body_is_drawn_with_its_contact_radius(room: Room) -> None:
    rows = _rows(room.rrd)
    n = len(room.evaluation.trace.times)
    robots = rows["world/robots"]["Points2D:radii"]
    targets = rows["world/targets"]["Points2D:radii"]
    assert [seq for seq, _ in robots] == list(range(n))
    assert [seq for seq, _ in targets] == list(range(n))
    body = [r.spec.body_radius for r in room.scenario.robots]
    radii = [ROOM_TARGET_RADII[t.id] for t in room.scenario.targets]
    for _, cell in robots:
        assert cell == pytest.approx(body, abs=1e-6)
    for _, cell in targets:
        assert cell == pytest.approx(radii, abs=1e-6)


def test_world_safety_is_the_hull_grown_by_d(room: Room) -> None:
    """Every vertex of world/safety is at distance d from the frame's hull (float32), and
    its edges are chords of the arcs, 10 degrees at most: never more than 0.4 % inside."""
    d = room.scenario.control.d
    strips: dict[int, Any] = dict(_rows(room.rrd)["world/safety"]["LineStrips2D:strips"])
    assert sorted(strips) == list(range(len(room.evaluation.trace.times)))
    for seq in (0, len(strips) // 2, len(strips) - 1):
        hull = convex_hull(room.evaluation.trace.targets[seq].tolist())
        (curve,) = strips[seq]
        points = [(float(x), float(y)) for x, y in curve]
        assert points[0] == points[-1]  # closed
        for p in points:
            assert distance_to_hull(hull, p) == pytest.approx(d, abs=2e-6)
        for p, q in itertools.pairwise(points):
            middle = ((p[0] + q[0]) / 2, (p[1] + q[1]) / 2)
            assert distance_to_hull(hull, middle) >= d * math.cos(math.pi / 36) - 2e-6


def test_the_closest_distances_are_the_frames_and_the_blueprint_shows_them(room: Room) -> None:
    frames = room.evaluation.trace.frames
    for name in ("min_robot_distance", "min_target_distance"):
        seqs, values = rrd.scalar_series(room.rrd, f"metrics/{name}")
        assert seqs.tolist() == list(range(len(frames)))
        assert values.tolist() == pytest.approx([getattr(f, name) for f in frames], abs=1e-12)
    views = _views(blueprint(["a", "b"]))
    shown = {path for contents in views.values() for path in contents}
    for robot in ("a", "b"):
        for name in SAFETY:
            assert f"robots/{robot}/safety/{name}" in shown
    assert {"metrics/min_robot_distance", "metrics/min_target_distance"} <= shown


def _views(bp: rrb.Blueprint) -> dict[str, list[str]]:
    """Every time series view of ``bp``, by name: the entities it lists."""
    found: dict[str, list[str]] = {}
    stack: list[Any] = [bp.root_container]
    while stack:
        item = stack.pop()
        if isinstance(item, rrb.TimeSeriesView):
            contents: Any = item.contents
            found[str(item.name)] = [str(c) for c in contents]
        elif isinstance(item, rrb.Container):
            stack += list(item.contents)
    return found


def test_the_recordings_metrics_use_the_angular_slots_as_fleet_eval_does(tmp_path: Path) -> None:
    """Four robots listed a, b, c, d but standing a, b, d, c counter-clockwise around the
    group: with ``order = "angular"`` the slots are not a rotation of the list, so e_A against
    the listed reference differs; the recording's e_A must be report.json's."""
    text = SCENARIO.replace("pose = [-2.5, 0.5, 3.0]", "pose = [0.0, 2.5, -1.5]")  # b: 90 deg
    text += '[[robots]]\nid = "d"\npose = [-2.5, 0.5, 3.0]\n'  # d: 180 deg; c stands at -90
    scenario = decode_scenario(text, "slots.toml", ["control.order=angular"])
    evaluation = evaluate(scenario)
    ids = [r.id for r in scenario.robots]
    out = tmp_path / "slots.rrd"
    rec = open_recording(scenario.name, ids, out=out)
    log_trace(RunLogger.of(rec, scenario), evaluation.trace)
    rec.disconnect()
    _, e_a = rrd.scalar_series(out, "metrics/e_A")
    assert float(e_a.mean()) == pytest.approx(evaluation.report.e_At, rel=1e-12)
    listed = FrameMeter(reference_positions(len(ids), scenario.control.d0), scenario.control.d)
    trace = evaluation.trace
    e_listed = np.mean([listed(trace.robots[k], trace.targets[k]).e_A for k in range(len(e_a))])
    assert abs(e_listed - evaluation.report.e_At) > 0.1  # the premise: the order matters


def _telemetry(robot: str, k: int, stamp: float, step: StepResult) -> Telemetry:
    return Telemetry(
        robot=robot, seq=k, frame_seq=k, stamp=stamp, status="ok", sent=1.0, **step_numbers(step)
    )


def test_the_live_recorder_draws_the_same_scene_and_numbers(room: Room, tmp_path: Path) -> None:
    """``fleet record``'s feed, given the lockstep run as frames and telemetry (the targets
    listed t2, t3, t1 in each frame), writes the entities of the lockstep recording, with each
    target's own radius and the same safety scalars."""
    scenario, trace = room.scenario, room.evaluation.trace
    out = tmp_path / "live.rrd"
    feed = _Feed(Team.of(scenario), 1.5, out, False, None)
    fleet = "viz-test"
    order = [1, 2, 0]
    ids = [r.id for r in scenario.robots]
    for k, stamp in enumerate(trace.times.tolist()):
        bodies = [
            Body(id=rid, kind="robot", x=float(x), y=float(y), yaw=float(yaw))
            for rid, (x, y, yaw) in zip(ids, trace.robots[k], strict=True)
        ]
        for j in order:
            x, y = trace.targets[k, j]
            bodies.append(Body(id=scenario.targets[j].id, kind="target", x=float(x), y=float(y)))
        frame = Frame(seq=k, stamp=stamp, bodies=bodies, sent=1.0)
        feed.frame(keys.frame(fleet), encode(frame))
        for rid, step in zip(ids, trace.steps[k], strict=True):
            feed.telemetry_sample(
                keys.telemetry(fleet, rid), encode(_telemetry(rid, k, stamp, step))
            )
    feed.release(everything=True)
    assert feed.logger is not None
    feed.logger.flush(final=True)
    feed.logger.rec.disconnect()

    assert rrd.entity_paths(out) == rrd.entity_paths(room.rrd)
    assert rrd.entity_paths(out, timed=True) == rrd.entity_paths(room.rrd, timed=True)
    assert rrd.static_cells(out, "world/arena") == rrd.static_cells(room.rrd, "world/arena")
    assert rrd.static_cells(out, "world/obstacles") == rrd.static_cells(room.rrd, "world/obstacles")
    radii = [ROOM_TARGET_RADII[scenario.targets[j].id] for j in order]
    for _, cell in _rows(out)["world/targets"]["Points2D:radii"]:
        assert cell == pytest.approx(radii, abs=1e-6)
    for k, robot in enumerate(ids):
        for name in SAFETY:
            frames, values = rrd.scalar_series(out, f"robots/{robot}/safety/{name}")
            assert frames.tolist() == list(range(len(trace.times)))
            assert values.tolist() == _safety_of(room.evaluation, k, name), (robot, name)
    for name in ("e_A", "min_target_distance"):
        assert rrd.scalar_series(out, f"metrics/{name}")[1].tolist() == pytest.approx(
            rrd.scalar_series(room.rrd, f"metrics/{name}")[1].tolist(), abs=1e-12
        )


def test_every_scene_path_is_documented() -> None:
    text = (Path(__file__).parents[3] / "docs" / "recording.md").read_text()
    for path in entity_paths(["{id}"], Team.of(_room_scenario())):
        assert f"`{path}`" in text, path


def test_the_series_of_the_room_has_its_scene_and_the_reports_closest_distances(
    room: Room,
) -> None:
    """What summary.png draws: series.npz of the lockstep run, with the scenario's scene."""
    scenario, evaluation = room.scenario, room.evaluation
    series = from_trace(
        evaluation.trace,
        scenario=scenario.name,
        method=scenario.control.method,
        d=scenario.control.d,
        robot_ids=[r.id for r in scenario.robots],
        **scene_fields(scenario),
    )
    assert series.arena is not None
    assert series.arena.tolist() == [-1.98, 1.98, -1.625, 1.625]
    assert series.obstacles is not None
    assert series.obstacles.tolist() == [[-1.0, 0.55, 0.2]]
    assert series.contact_distances() == ([0.44], [0.47, pytest.approx(0.52)])
    frames = evaluation.trace.frames
    assert series.min_robot_distance().tolist() == pytest.approx(
        [f.min_robot_distance for f in frames], abs=1e-12
    )
    assert series.min_target_distance().tolist() == pytest.approx(
        [f.min_target_distance for f in frames], abs=1e-12
    )
    report = evaluation.report
    assert float(series.min_target_distance().min()) == pytest.approx(
        report.min_robot_target_distance, abs=1e-12
    )


def test_a_dropped_out_robot_is_logged_inactive_with_no_numbers(tmp_path: Path) -> None:
    """``[[dropouts]]``: b is out of the active set from frame 10 to 20 (20 Hz); its
    status says ``inactive`` then, and none of its internals is logged for those frames, as a
    live agent answers (robot_agent/controller.py), not ``ok`` with zeros."""
    text = SCENARIO + '[[dropouts]]\nrobot = "b"\nstart = 0.5\nend = 1.0\n'
    scenario = decode_scenario(text, "drop.toml", [])
    evaluation = evaluate(scenario)
    ids = [r.id for r in scenario.robots]
    out = tmp_path / "drop.rrd"
    rec = open_recording(scenario.name, ids, out=out)
    log_trace(RunLogger.of(rec, scenario), evaluation.trace)
    rec.disconnect()
    rows = _rows(out)
    texts = [(seq, cell[0]) for seq, cell in rows["robots/b/status"]["TextLog:text"]]  # type: ignore[index]
    assert [(seq, text.split(":")[0]) for seq, text in texts] == [
        (0, "ok"),
        (10, "inactive"),
        (20, "ok"),
    ]
    assert "not in the active set" in texts[1][1]
    s_frames = [seq for seq, _ in rows["robots/b/s"]["Scalars:scalars"]]
    assert s_frames == [k for k in range(40) if not 10 <= k < 20]
    v = [cell[0] for _, cell in rows["robots/b/cmd/v"]["Scalars:scalars"]]  # type: ignore[index]
    assert v[10:20] == [0.0] * 10  # its command is zero, as its guard's
    assert [seq for seq, _ in rows["robots/a/s"]["Scalars:scalars"]] == list(range(40))

"""fleet.viz.recording: what a RunLogger writes, read back from the .rrd; the progress line."""

from __future__ import annotations

import io
import math
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from fleet.config.loader import decode_scenario
from fleet.eval.evaluate import evaluate
from fleet.live.progress import Progress
from fleet.viz.recording import RunLogger, entity_paths, log_trace, open_recording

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

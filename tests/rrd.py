"""Reading rerun recordings (.rrd) in tests: entity paths, scalar series, frames of an entity,
static data.

Every function streams the file's first recording with :class:`rerun.chunk.RrdReader`. Entity
paths are given and returned without the leading ``/`` (``robots/r1/e_g``), as
:func:`lab.viz.recording.entity_paths` lists them. Timeline queries look at the temporal chunks
only (a static chunk, e.g. a series' style, has no ``frame`` column) and skip null cells (an
entity without a row at some seq of a batch gets a null cell there).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rerun.chunk import RrdReader

FRAME = "frame"
SCALARS = "Scalars:scalars"
POSITIONS = "Points2D:positions"
_PROPERTIES = "__properties"


def _batches(path: Path, entity: str) -> Iterator[Any]:
    """The record batch of every temporal chunk of ``entity`` (with a ``frame`` column)."""
    wanted = "/" + entity.strip("/")
    for chunk in RrdReader(path).stream():
        if chunk.entity_path != wanted or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if FRAME in batch.schema.names:
            yield batch


def _cells(path: Path, entity: str, column: str) -> Iterator[tuple[int, Any]]:
    """(frame, cell) for every non-null cell of ``column`` of ``entity``, in file order."""
    for batch in _batches(path, entity):
        if column not in batch.schema.names:
            continue
        frames = batch.column(FRAME).to_pylist()
        cells = batch.column(column).to_pylist()
        for frame, cell in zip(frames, cells, strict=True):
            if cell is not None and frame is not None:
                yield int(frame), cell


def entity_paths(path: Path, *, timed: bool = False) -> set[str]:
    """Every entity path with a chunk in the recording, without the leading ``/``; with
    ``timed``, only those with a data cell on the ``frame`` timeline (a series' static style
    alone does not count)."""
    found = set()
    for chunk in RrdReader(path).stream():
        entity = chunk.entity_path.lstrip("/")
        if not entity or entity.startswith(_PROPERTIES):
            continue
        if timed and not _has_timed_data(chunk):
            continue
        found.add(entity)
    return found


def _has_timed_data(chunk: Any) -> bool:
    if chunk.is_static:
        return False
    batch = chunk.to_record_batch()
    if FRAME not in batch.schema.names:
        return False
    data = [f.name for f in batch.schema if f.metadata and f.metadata.get(b"rerun:kind") == b"data"]
    return any(batch.column(name).null_count < batch.num_rows for name in data)


def scalar_series(
    path: Path, entity: str, component: int = 0
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """(frames, values) of ``entity``'s ``Scalars:scalars``, sorted by frame (stable): the
    ``component``-th scalar of each non-null cell (0 for a plain series, 0/1 for x/y)."""
    rows = [(frame, float(cell[component])) for frame, cell in _cells(path, entity, SCALARS)]
    rows.sort(key=lambda row: row[0])
    frames = np.array([frame for frame, _ in rows], dtype=np.int64)
    values = np.array([value for _, value in rows], dtype=np.float64)
    return frames, values


def static_cells(path: Path, entity: str) -> dict[str, Any]:
    """``entity``'s static data, component (``LineStrips2D:strips``) -> its cell, as the viewer
    shows it: a later static chunk replaces the components it has."""
    wanted = "/" + entity.strip("/")
    found: dict[str, Any] = {}
    for chunk in RrdReader(path).stream():
        if chunk.entity_path != wanted or not chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        for field in batch.schema:
            if field.metadata and field.metadata.get(b"rerun:kind") == b"data":
                cells = [c for c in batch.column(field.name).to_pylist() if c is not None]
                if cells:
                    found[field.name] = cells[-1]
    return found


def frames_of(path: Path, entity: str) -> list[int]:
    """The sorted frame seqs (repeats kept) at which ``entity`` has non-null 2D positions."""
    return sorted(frame for frame, _ in _cells(path, entity, POSITIONS))


def blueprint_count(path: Path) -> int:
    """How many blueprint stores the file holds."""
    return len(RrdReader(path).blueprints())


def readable(path: Path) -> int:
    """Stream the whole file (raises if it cannot be read); the number of chunks."""
    return sum(1 for _ in RrdReader(path).stream())

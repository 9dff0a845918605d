"""Append-only per-frame columns on disk: what a long live run measures, without holding it.

``fleet up``'s monitor measures each frame as it streams in and appends the frame's row here,
one file per column, so that its memory does not grow with the length of the run (issue 12:
it grew by 0.24 MB/s while it held every frame). At the end the columns come back as
read-only memory maps, contiguous arrays of shape ``(rows, *shape)`` that numpy reduces
exactly as it would arrays built in memory, and the files are removed.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from numpy.typing import DTypeLike, NDArray

_BUFFER = 64 * 1024  # bytes each column's file buffers before it writes


class Spool:
    """Rows of fixed-shape columns, appended to files in a fresh directory under ``parent``
    (the system's temporary directory when None), created at the first row."""

    def __init__(
        self,
        columns: Mapping[str, tuple[DTypeLike, tuple[int, ...]]],
        parent: Path | None = None,
    ) -> None:
        self.columns = {
            name: (np.dtype(dtype), tuple(shape)) for name, (dtype, shape) in columns.items()
        }
        self.parent = parent
        self.rows = 0
        self.directory: Path | None = None
        self._files: dict[str, BinaryIO] = {}

    def append(self, **row: Any) -> None:
        """One row: a value of each column's shape (anything ``np.asarray`` takes)."""
        if set(row) != set(self.columns):
            missing = sorted(set(self.columns) - set(row))
            extra = sorted(set(row) - set(self.columns))
            raise ValueError(f"spool row: missing columns {missing}, unknown columns {extra}")
        if self.directory is None:
            self._open()
        for name, (dtype, shape) in self.columns.items():
            value = np.asarray(row[name], dtype=dtype)
            if value.shape != shape:
                raise ValueError(f"spool column {name}: shape {value.shape}, expected {shape}")
            self._files[name].write(value.tobytes())
        self.rows += 1

    def read(self) -> dict[str, NDArray[Any]]:
        """Every column, ``(rows, *shape)``, read-only; the files are closed and removed (the
        maps stay valid), so the spool is read once."""
        for f in self._files.values():
            f.close()
        out: dict[str, NDArray[Any]] = {}
        for name, (dtype, shape) in self.columns.items():
            if self.rows == 0 or self.directory is None:
                out[name] = np.empty((0, *shape), dtype=dtype)
            else:
                path = self.directory / name
                out[name] = np.memmap(path, dtype=dtype, mode="r", shape=(self.rows, *shape))
        self.remove()
        return out

    def remove(self) -> None:
        """Close and delete the files (idempotent)."""
        for f in self._files.values():
            f.close()
        self._files = {}
        if self.directory is not None:
            shutil.rmtree(self.directory, ignore_errors=True)
            self.directory = None

    def _open(self) -> None:
        if self.parent is not None:
            self.parent.mkdir(parents=True, exist_ok=True)
        self.directory = Path(tempfile.mkdtemp(prefix="spool-", dir=self.parent))
        self._files = {
            name: open(self.directory / name, "wb", buffering=_BUFFER)  # noqa: SIM115
            for name in self.columns
        }

"""What the bridge needs from a motion-capture source, whatever the rig.

A source is built with whatever it needs (a Zenoh session, a rig's address, a file), then
``start``-ed with a callback that receives every :class:`~fleet.messages.Frame` it produces, on
the source's own thread, and ``close``-d at the end (idempotent; no callback runs after
``close`` returns). Sources are context managers that close on exit. ``dropped`` counts inputs
the source could not turn into a frame.

Sources today: ``sim`` (:mod:`mocap_bridge.sim_source`), ``replay``
(:mod:`mocap_bridge.replay_source`) and ``motioncapture``
(:mod:`mocap_bridge.motioncapture_source`). Planned: ``qualisys`` through qtm-rt.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from types import TracebackType
from typing import Protocol, Self

from fleet.messages import Frame

FrameCallback = Callable[[Frame], None]


class Source(Protocol):
    """A motion-capture source: started with a frame callback, closed at the end."""

    @property
    def name(self) -> str:
        """Short name for logs, e.g. ``"sim"``."""
        ...

    @property
    def dropped(self) -> int:
        """Inputs dropped so far because they could not be decoded into a frame."""
        ...

    def start(self, on_frame: FrameCallback) -> None:
        """Begin delivering frames to ``on_frame``; raises RuntimeError if already started."""
        ...

    def close(self) -> None:
        """Stop delivering frames and release what the source holds; safe to call twice."""
        ...

    def __enter__(self) -> Self: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...


class ThreadSource:
    """A source that produces frames on a thread of its own: subclasses give ``name``,
    ``dropped`` and ``_run``, which returns when ``_stop`` is set (or when it has no more)."""

    name = "thread"

    def __init__(self) -> None:
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def dropped(self) -> int:
        return 0

    @property
    def finished(self) -> bool:
        """Started, and its thread has returned."""
        return self._thread is not None and not self._thread.is_alive()

    def _run(self, on_frame: FrameCallback) -> None:
        raise NotImplementedError

    def start(self, on_frame: FrameCallback) -> None:
        if self._thread is not None or self._stop.is_set():
            raise RuntimeError(f"{type(self).__name__}: already started or closed")
        self._thread = threading.Thread(target=self._run, args=(on_frame,), daemon=True,
                                        name=self.name)  # fmt: skip
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(5.0)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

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

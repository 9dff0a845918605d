"""What the bridge needs from a motion-capture source, whatever the rig.

A source is built with whatever it needs (a Zenoh session, a rig's address, a file), then
``start``-ed with a callback that receives every :class:`~fleet.wire.messages.Frame` it produces, on
the source's own thread, and ``close``-d at the end (idempotent; no callback runs after
``close`` returns). Sources are context managers that close on exit. ``dropped`` counts inputs
the source could not turn into a frame.

The details are in docs/rig-file.md, "`mocap_bridge/source.py`".
"""

from __future__ import annotations

import importlib
import math
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import TYPE_CHECKING, Literal, NamedTuple, Protocol

from fleet.config.rig import Rig, RigBody
from fleet.node.closing import Closing
from fleet.node.extras import needs_extra
from fleet.wire.messages import Body, Frame, LogFn

if TYPE_CHECKING:
    import zenoh
    from typing_extensions import Self  # typing.Self from Python 3.11

FrameCallback = Callable[[Frame], None]


class RawPose(NamedTuple):
    """One body as the mocap system gives it, before the rig's transform: ``position`` (x, y,
    z in the rig's units) and ``forward``, the body's own x axis in mocap axes (the first
    column of its rotation matrix). What ``fleet check-rig`` reads the axes from."""

    position: tuple[float, float, float]
    forward: tuple[float, float, float]


RawCallback = Callable[[float, Sequence[RawPose | None]], None]
"""(stamp s, the pose of each rig body in the rig's order, None when not tracked): a rig
source's frames before the transform, for ``fleet check-rig``."""


class SourceError(ValueError):
    """A source that cannot be set up or read (its file, address, options or rig); ``str()`` is
    one line. The bridge exits with ``USAGE`` on it, without importing every source to catch
    its own subclass."""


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


@dataclass(frozen=True)
class SourceOptions:
    """What ``--source KIND [ARG]`` and the source flags (or a rig's ``[source]``) say, for a
    vendor's check and opener."""

    arg: str | None = None  # replay's FILE, motioncapture's TYPE, qualisys's HOST[:PORT], ...
    replay_speed: float = 1.0
    rig: Rig | None = None  # ``--rig FILE``, loaded
    mocap_options: tuple[tuple[str, str], ...] = ()  # ``--mocap-option KEY=VALUE``
    log: LogFn | None = None  # the source's warnings (the bridge's log.warning)
    info: LogFn | None = None  # one line of what was opened (the bridge's log.info)
    raw: RawCallback | None = None  # a rig source's poses before the transform (check-rig)


Opener = Callable[["zenoh.Session | None", str, SourceOptions], "Source"]
"""(the bridge's session, None before it opens; the fleet; the options) -> the source."""


@dataclass(frozen=True)
class Vendor:
    """One mocap source, as its module's ``VENDOR`` declares it (:mod:`mocap_bridge.registry`).

    ``check`` says in one line what the source would stream, or raises SourceError, without
    connecting (the bridge runs it before its session opens); ``open`` builds it. A vendor
    with a ``rig_field`` is a rig file's ``[source] kind``: that field (``address`` or
    ``type``) holds its ARG, and ``rig_needs`` says what the field is when it is missing."""

    kind: str  # ``--source KIND``, and ``kind`` in a rig's ``[source]``
    rank: int  # where it is listed in the help and the errors, lowest first
    help: str  # what ``--help`` says of it, in parentheses after ``KIND ARG``
    check: Callable[[SourceOptions], str]
    open: Opener
    arg: str | None = None  # its ARG's metavar (FILE, TYPE, HOST[:PORT]); None: it takes none
    libraries: tuple[str, ...] = ()  # the modules it imports once chosen, from ``extra``
    extra: str | None = None  # the pyproject extra that installs ``libraries``
    rig_field: Literal["address", "type"] | None = None
    rig_needs: str = ""  # e.g. "an address (HOST[:PORT] of QTM)"
    option_help: str = ""  # what ``--mocap-option``'s help says of its options
    session: bool = False  # reads the fleet through the bridge's session (opened after it)
    ends: bool = False  # has a last frame: the bridge waits for a subscriber, stops after it

    @property
    def usage(self) -> str:
        """``KIND`` or ``KIND ARG``."""
        return self.kind if self.arg is None else f"{self.kind} {self.arg}"

    def load(self, what: str) -> None:
        """Import the vendor's libraries; SourceError ``WHAT needs the [EXTRA] extra ...`` (one
        line, :func:`fleet.node.extras.needs_extra`) when one of them is not installed."""
        for library in self.libraries:
            try:
                importlib.import_module(library)
            except ModuleNotFoundError as err:
                missing = (err.name or "").partition(".")[0]
                if self.extra is None or missing not in self.libraries:
                    raise
                raise SourceError(needs_extra(what, self.extra, missing)) from None


def rig_where(where: str, rig: Rig) -> str:
    """A rig source's check line: ``WHERE, N bodies of rig NAME at R Hz``."""
    return f"{where}, {len(rig.bodies)} bodies of rig {rig.name} at {rig.rate:g} Hz"


def needs(options: SourceOptions, kind: str, what: str) -> tuple[str, Rig]:
    """The ARG and the rig of a rig source; SourceError ``--source KIND needs WHAT and --rig
    FILE`` without either."""
    if options.arg is None or options.rig is None:
        raise SourceError(f"--source {kind} needs {what} and --rig FILE")
    return options.arg, options.rig


class ThreadSource(Closing, ABC):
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

    @abstractmethod
    def _run(self, on_frame: FrameCallback) -> None:
        """Deliver frames to ``on_frame`` until ``_stop`` is set (or there are no more)."""

    def start(self, on_frame: FrameCallback) -> None:
        if self._thread is not None or self._stop.is_set():
            raise RuntimeError(f"{type(self).__name__}: already started or closed")
        self._thread = threading.Thread(
            target=self._run, args=(on_frame,), daemon=True, name=self.name
        )
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(5.0)


def repeated_ids(bodies: Iterable[Body]) -> list[str]:
    """The ids that appear more than once among ``bodies``, in the order of their repeat."""
    seen: set[str] = set()
    twice: list[str] = []
    for body in bodies:
        if body.id in seen and body.id not in twice:
            twice.append(body.id)
        seen.add(body.id)
    return twice


def raw_pose(position: Sequence[float], forward: Sequence[float]) -> RawPose | None:
    """A mocap pose, or None (not tracked) when a number is missing or not finite."""
    if len(position) != 3 or len(forward) != 3:
        return None
    p = (float(position[0]), float(position[1]), float(position[2]))
    f = (float(forward[0]), float(forward[1]), float(forward[2]))
    if not all(math.isfinite(v) for v in (*p, *f)):
        return None
    return RawPose(p, f)


def rig_body(rig: Rig, spec: RigBody, pose: RawPose | None) -> Body:
    """Rig body ``spec`` at mocap ``pose`` in the world frame (:meth:`Rig.to_world_pose`);
    ``valid = false`` with NaN numbers when it is None (not tracked, a non-finite number)."""
    if pose is None:
        return Body(id=spec.id, kind=spec.kind, x=math.nan, y=math.nan, yaw=math.nan, valid=False)
    wx, wy, wyaw = rig.to_world_pose(pose.position, pose.forward)
    return Body(id=spec.id, kind=spec.kind, x=wx, y=wy, yaw=wyaw)


def pose_frame(
    rig: Rig,
    specs: Iterable[RigBody],
    poses: Iterable[RawPose | None],
    seq: int,
    stamp: float,
    mocap_frame: int = -1,
) -> Frame:
    """One frame of rig bodies ``specs`` at their mocap ``poses`` (:func:`rig_body`, in order):
    what every rig source sends."""
    bodies = [rig_body(rig, spec, pose) for spec, pose in zip(specs, poses, strict=True)]
    return Frame(seq=seq, stamp=stamp, bodies=bodies, mocap_frame=mocap_frame)


class RateMonitor:
    """The frame rate measured over ``window`` s at a time, and a warning (counted in
    ``warnings``, logged as ``WHAT: R Hz, outside RATE Hz +- T %``) each window it is outside
    the rig's band. ``restart`` forgets the open window (after a reconnect: the gap is not a
    rate)."""

    def __init__(self, rig: Rig, what: str, log: LogFn | None, window: float = 2.0) -> None:
        if not window > 0.0:
            raise ValueError(f"RateMonitor: window must be > 0, got {window}")
        self.rig = rig
        self.what = what
        self.window = window
        self.warnings = 0
        self.last_rate: float | None = None
        self._log = log
        self._start: float | None = None
        self._count = 0

    def restart(self) -> None:
        self._start = None

    def tick(self, now: float) -> float | None:
        """One frame at monotonic time ``now``; the rate (Hz) when this frame closes a window."""
        if self._start is None:
            self._start, self._count = now, 0
            return None
        self._count += 1
        elapsed = now - self._start
        if elapsed < self.window:
            return None
        rate = self._count / elapsed
        self.last_rate = rate
        self._start, self._count = now, 0
        if not self.rig.rate_ok(rate):
            self.warnings += 1
            if self._log is not None:
                self._log(
                    f"{self.what}: {rate:.1f} Hz, outside {self.rig.rate:g} Hz "
                    f"+- {100 * self.rig.rate_tolerance:g} %"
                )
        return rate

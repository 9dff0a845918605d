"""The ``qualisys`` source: QTM's real-time server through Qualisys' own asyncio SDK, ``qtm-rt``.

The details are in docs/hardware.md, "The qualisys source".
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import struct
import threading
import time
import xml.etree.ElementTree as ET
from collections.abc import Awaitable, Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, TypeVar

import zenoh

from fleet.config.rig import Rig, RigBody
from fleet.wire.messages import Frame, LogFn
from mocap_bridge.source import (
    FrameCallback,
    RateMonitor,
    RawCallback,
    RawPose,
    Source,
    SourceError,
    SourceOptions,
    ThreadSource,
    Vendor,
    needs,
    pose_frame,
    raw_pose,
    rig_where,
)

if TYPE_CHECKING:
    import qtm_rt  # imported where it is used, once the source is chosen (the mocap extra)

DEFAULT_PORT = 22223  # QTM's little-endian RT port
PROTOCOL_VERSION = "1.25"
BACKOFF = (0.5, 5.0)  # s, first and longest wait between connection attempts
_RATE_WINDOW = 2.0  # s over which the frame rate is measured
_STALL = 2.0  # s without a frame on a live connection before saying so
_SAY_DROPPED_EVERY = 1.0  # s, at most one line about dropped packets per this
_FRAMES = ("allframes", "frequency", "frequencydivisor")

T = TypeVar("T")
PacketHandler = Callable[[Any], None]  # qtm-rt's on_packet, called with a qtm_rt.QRTPacket

# One QTM body in a data packet: position (x, y, z) mm, rotation matrix (9 floats, column-major)
QtmBody = tuple[Sequence[float], Sequence[float]]


class QualisysError(SourceError):
    """A qualisys source that cannot be set up (address, option, rig); ``str()`` is one line."""


def parse_address(text: str) -> tuple[str, int]:
    """``HOST``, ``HOST:PORT`` or ``[V6ADDR]:PORT`` -> (host, port); port 22223 by default."""
    host, port = text, DEFAULT_PORT
    if text.startswith("["):
        end = text.find("]")
        if end < 0 or (text[end + 1 :] and not text[end + 1 :].startswith(":")):
            raise QualisysError(f"qualisys: bad address {text!r}, expected HOST[:PORT]")
        host, rest = text[1:end], text[end + 2 :]
        port_text = rest if text[end + 1 :] else None
    elif text.count(":") == 1:
        host, port_text = text.split(":")
    else:
        port_text = None
    if port_text is not None:
        if not port_text.isdigit() or not 0 < int(port_text) < 65536:
            raise QualisysError(f"qualisys: bad port in {text!r}, expected 1..65535")
        port = int(port_text)
    if not host:
        raise QualisysError(f"qualisys: no host in {text!r}, expected HOST[:PORT]")
    return host, port


def stream_rate(text: str) -> str:
    """The ``frames`` option: ``allframes``, ``frequency:N`` or ``frequencydivisor:N`` (N >= 1)."""
    kind, sep, n = text.lower().partition(":")
    if kind not in _FRAMES or (kind == "allframes") == bool(sep) or (sep and not n.isdigit()):
        raise QualisysError(
            f"qualisys: frames={text!r}, expected allframes, frequency:N or frequencydivisor:N"
        )
    if sep and int(n) < 1:
        raise QualisysError(f"qualisys: frames={text!r}: N must be >= 1")
    return text.lower()


def check_setup(rig: Rig, options: Mapping[str, str] | None) -> str:
    """The ``frames`` argument for QTM, after checking that ``rig`` and ``options`` fit a
    qualisys source (QualisysError, one line, if not): what ``mocap-bridge`` checks before its
    session opens."""
    if rig.transform.units != "mm":
        raise QualisysError(
            f"qualisys: QTM streams millimetres: rig {rig.name!r} needs "
            f"units = 'mm' in [transform], not {rig.transform.units!r}"
        )
    extra = sorted(set(options or {}) - {"frames"})
    if extra:
        raise QualisysError(
            f"qualisys: unknown --mocap-option {', '.join(extra)} (qualisys takes frames=...)"
        )
    return stream_rate((options or {}).get("frames", "allframes"))


def body_names(xml: bytes | str) -> list[str]:
    """The 6DOF body names of a ``GetParameters 6D`` reply, in QTM's (the data's) order."""
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as err:
        raise ValueError(f"6D parameters are not XML: {err}") from err
    six_d = root if root.tag == "The_6D" else root.find("The_6D")
    if six_d is None:
        raise ValueError("6D parameters without a The_6D element")
    names = []
    for body in six_d.findall("Body"):
        name = body.findtext("Name")
        if name is None:
            raise ValueError("6D parameters: a Body without a Name")
        names.append(name.strip())
    return names


def matrix_yaw(m: Sequence[float]) -> float:
    """Heading in the ground plane (rad from +x) of QTM's 6D rotation matrix.

    QTM sends the 9 elements column by column (r11, r21, r31, r12, ...): the first column is
    the body's x axis in the global frame (:func:`matrix_forward`), and its angle in the xy
    plane is the heading of a Z-up rig (the rig's transform does the general case).
    """
    return math.atan2(float(m[1]), float(m[0]))


def matrix_forward(m: Sequence[float]) -> tuple[float, float, float]:
    """The body's x axis in QTM's frame: the first column of the 6D rotation matrix."""
    return (float(m[0]), float(m[1]), float(m[2]))


def body_slots(rig: Rig, names: Sequence[str]) -> list[tuple[RigBody, int | None]]:
    """Each rig body with its index among QTM's 6D bodies (None when QTM has no such body)."""
    index = {name: k for k, name in reversed(list(enumerate(names)))}  # the first one counts
    return [(spec, index.get(spec.name)) for spec in rig.bodies]


def qtm_poses(
    slots: Sequence[tuple[RigBody, int | None]], bodies: Sequence[QtmBody]
) -> list[RawPose | None]:
    """Each rig body's pose in QTM's frame from the 6D bodies of a packet (in QTM's order);
    None for a body QTM does not have or reports with NaN."""
    out: list[RawPose | None] = []
    for _, k in slots:
        if k is None:
            out.append(None)
            continue
        position, matrix = bodies[k]
        if len(position) != 3 or len(matrix) != 9:
            raise ValueError(
                f"6D body {k}: {len(position)} coordinates, {len(matrix)} matrix elements"
            )
        out.append(raw_pose(position, matrix_forward(matrix)))
    return out


def qtm_frame(
    rig: Rig,
    slots: Sequence[tuple[RigBody, int | None]],
    seq: int,
    stamp: float,
    mocap_frame: int,
    bodies: Sequence[QtmBody],
    *,
    poses: Sequence[RawPose | None] | None = None,
) -> Frame:
    """One frame of the rig's bodies from the 6D bodies of a QTM packet (in QTM's order), or
    from their ``poses`` (:func:`qtm_poses`) when given."""
    poses = qtm_poses(slots, bodies) if poses is None else poses
    return pose_frame(rig, (spec for spec, _ in slots), poses, seq, stamp, mocap_frame)


class MocapClock:
    """QTM timestamps (us) -> stamps (s since the first frame) that never go back.

    Within one connection, stamps follow QTM's timestamp. After :meth:`resync` (a reconnect), or
    when QTM's timestamp does not move forward, the next stamp is the previous one plus the
    monotonic time between the two frames.
    """

    def __init__(self) -> None:
        self._last_us: int | None = None
        self._last_stamp: float | None = None
        self._last_now = 0.0

    def resync(self) -> None:
        self._last_us = None

    def stamp(self, timestamp_us: int, now: float) -> float:
        if self._last_stamp is None:
            stamp = 0.0
        elif self._last_us is not None and timestamp_us > self._last_us:
            stamp = self._last_stamp + (timestamp_us - self._last_us) / 1e6
        else:
            stamp = self._last_stamp + max(now - self._last_now, 1e-6)
        self._last_us, self._last_stamp, self._last_now = timestamp_us, stamp, now
        return stamp


class _QtmLogReasons(logging.Handler):
    """The last error qtm-rt logged on one thread (it logs, then returns None from connect)."""

    def __init__(self, thread: int) -> None:
        super().__init__(logging.ERROR)
        self.thread = thread
        self.last = ""

    def emit(self, record: logging.LogRecord) -> None:
        if record.thread == self.thread:
            self.last = record.getMessage()


class _InterruptedError(Exception):
    """A wait on QTM cut short by ``close`` or by the loss of the connection."""


class _Link:
    """One connection attempt: set ``lost`` when qtm-rt says the connection is gone."""

    def __init__(self, wake: asyncio.Event) -> None:
        self.lost = False
        self.reason = ""
        self._wake = wake

    def on_disconnect(self, exc: BaseException | None) -> None:
        self.lost = True
        self.reason = str(exc) if exc is not None else "closed by QTM"
        self._wake.set()


class QualisysSource(ThreadSource):
    """Streams 6D frames from QTM at ``host:port``; frames of the rig's bodies."""

    name = "qualisys"

    def __init__(
        self,
        host: str,
        port: int,
        rig: Rig,
        log: LogFn | None = None,
        *,
        options: Mapping[str, str] | None = None,
        rate_window: float = _RATE_WINDOW,
        backoff: tuple[float, float] = BACKOFF,
        timeout: float = 5.0,
        stall: float = _STALL,
        raw: RawCallback | None = None,
    ) -> None:
        """``raw``, when given, also receives every packet's poses before the transform."""
        super().__init__()
        self.frames_arg = check_setup(rig, options)
        self.host, self.port, self.rig = host, port, rig
        self.backoff = backoff
        self.timeout = timeout
        self.stall = stall
        self._log = log
        self._raw = raw
        self._rate = RateMonitor(rig, f"qualisys {host}:{port}", log, rate_window)
        self._clock = MocapClock()
        self._dropped = 0
        self._said_dropped = -math.inf
        self.frames = 0
        self.connections = 0  # connections that got as far as streaming
        self.attempts = 0
        self._last_frame_at = 0.0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._wake: asyncio.Event | None = None

    @property
    def dropped(self) -> int:
        return self._dropped

    @property
    def rate_warnings(self) -> int:
        return self._rate.warnings

    def _say(self, message: str) -> None:
        if self._log is not None:
            self._log(message)

    def close(self) -> None:
        self._stop.set()
        loop, wake = self._loop, self._wake
        if loop is not None and wake is not None:
            with contextlib.suppress(RuntimeError):  # the loop is already closed
                loop.call_soon_threadsafe(wake.set)
        super().close()

    def _run(self, on_frame: FrameCallback) -> None:
        asyncio.run(self._main(on_frame))

    async def _pause(self, seconds: float) -> None:
        """Sleep up to ``seconds``, or until woken (close, a lost connection)."""
        assert self._wake is not None
        with contextlib.suppress(asyncio.TimeoutError):  # TimeoutError itself from Python 3.11
            await asyncio.wait_for(self._wake.wait(), seconds)
        self._wake.clear()

    async def _main(self, on_frame: FrameCallback) -> None:
        loop = asyncio.get_running_loop()
        self._wake = asyncio.Event()
        self._loop = loop
        loop.set_exception_handler(self._on_loop_error)
        reasons = _QtmLogReasons(threading.get_ident())  # why qtm_rt.connect gave None
        logging.getLogger("qtm_rt").addHandler(reasons)
        try:
            delay = self.backoff[0]
            while not self._stop.is_set():
                self.attempts += 1
                streamed, what = await self._session(loop, on_frame, reasons)
                if self._stop.is_set():
                    break
                if streamed:
                    delay = self.backoff[0]
                self._say(f"qualisys: {what}; next attempt in {delay:g} s")
                self._wake.clear()  # a wake-up from the lost link, not from close
                await self._pause(delay)
                delay = min(2.0 * delay, self.backoff[1])
        finally:
            logging.getLogger("qtm_rt").removeHandler(reasons)

    def _on_loop_error(self, loop: asyncio.AbstractEventLoop, context: dict[str, Any]) -> None:
        error = f"{context.get('message', 'error')} {context.get('exception', '')!s}".strip()
        if "protocol" in context:  # qtm-rt could not parse a packet: asyncio closes the link
            self._drop(error)
        else:
            self._say(f"qualisys: {error}")

    def _drop(self, why: str) -> None:
        self._dropped += 1
        now = time.monotonic()
        if now - self._said_dropped >= _SAY_DROPPED_EVERY:
            self._said_dropped = now
            self._say(f"qualisys: dropped a malformed packet ({self._dropped} so far): {why}")

    async def _guard(self, awaitable: Awaitable[T]) -> T:
        """``await awaitable``, unless ``close`` or the loss of the connection comes first."""
        assert self._wake is not None
        task = asyncio.ensure_future(awaitable)
        woken = asyncio.ensure_future(self._wake.wait())
        try:
            await asyncio.wait({task, woken}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            woken.cancel()
        if task.done():
            return task.result()
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await task
        raise _InterruptedError

    async def _session(
        self, loop: asyncio.AbstractEventLoop, on_frame: FrameCallback, reasons: _QtmLogReasons
    ) -> tuple[bool, str]:
        """One connection, from connect to its loss (or close): whether frames were streamed,
        and what ended it."""
        import qtm_rt

        assert self._wake is not None
        where = f"{self.host}:{self.port} (attempt {self.attempts})"
        link = _Link(self._wake)
        reasons.last = ""
        try:
            connection = await self._guard(
                asyncio.wait_for(
                    qtm_rt.connect(
                        self.host,
                        self.port,
                        version=PROTOCOL_VERSION,
                        loop=loop,
                        on_disconnect=link.on_disconnect,
                        on_event=self._on_event,
                        timeout=self.timeout,
                    ),
                    self.timeout,
                )
            )
        except (asyncio.TimeoutError, OSError, _InterruptedError) as err:
            return False, f"cannot connect to QTM at {where}: {err or 'no answer'}"
        if connection is None:  # qtm-rt: refused, unreachable, or the version was refused
            return False, f"cannot connect to QTM at {where}: {reasons.last or 'refused'}"
        streamed, what = False, ""
        try:
            names = body_names(await self._guard(connection.get_parameters(["6d"])))
            slots = self._announce(names, where)
            self._clock.resync()
            self._rate.restart()
            handler = self._packet_handler(slots, len(names), on_frame)
            await self._guard(
                connection.stream_frames(
                    frames=self.frames_arg, components=["6d"], on_packet=handler
                )
            )
            streamed = True
            self.connections += 1
            await self._stream(link, where)
        except _InterruptedError:
            pass
        except (qtm_rt.QRTCommandException, ValueError, asyncio.TimeoutError, OSError) as err:
            what = "no answer from QTM" if isinstance(err, asyncio.TimeoutError) else str(err)
            what = f"QTM at {where}: {what}"
        finally:
            await self._hang_up(connection, link)
        if link.lost and not what:
            what = f"lost the connection to QTM at {where}: {link.reason}"
        return streamed, what or f"QTM at {where} hung up"

    async def _stream(self, link: _Link, where: str) -> None:
        """Wait while frames flow; say once per stall when none come on a live connection."""
        self._last_frame_at = time.monotonic()
        stalled = False
        while not (link.lost or self._stop.is_set()):
            await self._pause(self.stall / 4)
            quiet = time.monotonic() - self._last_frame_at
            if quiet >= self.stall and not stalled:
                self._say(
                    f"qualisys: no frame from {where} for {quiet:.1f} s "
                    "(is QTM measuring in real time?)"
                )
            stalled = quiet >= self.stall

    async def _hang_up(self, connection: qtm_rt.QRTConnection, link: _Link) -> None:
        import qtm_rt

        if connection.has_transport():
            if not link.lost:
                with contextlib.suppress(qtm_rt.QRTCommandException, asyncio.TimeoutError, OSError):
                    await asyncio.wait_for(connection.stream_frames_stop(), 1.0)
            connection.disconnect()

    def _announce(self, names: Sequence[str], where: str) -> list[tuple[RigBody, int | None]]:
        """Say what the rig and QTM disagree on; the rig's bodies with their QTM indices."""
        slots = body_slots(self.rig, names)
        missing = [spec.name for spec, k in slots if k is None]
        unknown = sorted(set(names) - {spec.name for spec in self.rig.bodies})
        self._say(
            f"qualisys: connected to QTM at {where}: {len(names)} 6DOF bodies, "
            f"{len(slots) - len(missing)} of the rig's {len(slots)}"
        )
        if missing:
            self._say(
                f"qualisys: warning: rig bodies not in QTM's 6DOF bodies, sent "
                f"valid=false: {', '.join(missing)}"
            )
        if unknown:
            self._say(f"qualisys: ignoring QTM bodies not in the rig: {', '.join(unknown)}")
        return slots

    def _on_event(self, event: qtm_rt.QRTEvent) -> None:
        self._say(f"qualisys: QTM event {getattr(event, 'name', event)}")

    def _packet_handler(
        self, slots: list[tuple[RigBody, int | None]], count: int, on_frame: FrameCallback
    ) -> PacketHandler:
        def on_packet(packet: Any) -> None:
            if self._stop.is_set():
                return
            now = time.monotonic()
            self._last_frame_at = now
            try:
                got = packet.get_6d()
                if got is None:
                    raise ValueError("no 6D component")
                info, bodies = got
                if info.body_count != count:
                    raise ValueError(f"{info.body_count} 6D bodies, the parameters have {count}")
                qtm_bodies = [(position, rotation.matrix) for position, rotation in bodies]
                stamp = self._clock.stamp(packet.timestamp, now)
                poses = qtm_poses(slots, qtm_bodies)
                frame = qtm_frame(
                    self.rig, slots, self.frames, stamp, packet.framenumber, qtm_bodies, poses=poses
                )
            except (struct.error, ValueError, IndexError, TypeError) as err:
                self._drop(f"frame {getattr(packet, 'framenumber', '?')}: {err}")
                return
            if self._raw is not None:
                self._raw(stamp, poses)
            on_frame(frame)
            self.frames += 1
            self._rate.tick(now)

        return on_packet


_NEEDS = "a HOST[:PORT] (the QTM computer)"


def _check(options: SourceOptions) -> str:
    address, rig = needs(options, "qualisys", _NEEDS)
    VENDOR.load("--source qualisys")
    host, port = parse_address(address)
    frames = check_setup(rig, dict(options.mocap_options))
    return rig_where(f"qualisys {host}:{port} (frames={frames})", rig)


def _open(session: zenoh.Session | None, fleet: str, options: SourceOptions) -> Source:
    address, rig = needs(options, "qualisys", _NEEDS)
    host, port = parse_address(address)
    source = QualisysSource(
        host, port, rig, log=options.log, options=dict(options.mocap_options), raw=options.raw
    )
    if options.info is not None:
        options.info(
            f"qualisys {host}:{port} ({source.frames_arg}): {len(rig.bodies)} bodies of rig "
            f"{rig.name!r}, {rig.rate:g} Hz +- {100 * rig.rate_tolerance:g} %"
        )
    return source


VENDOR = Vendor(
    kind="qualisys",
    rank=2,
    arg="HOST[:PORT]",
    help="QTM's real-time server through qtm-rt, port 22223 by default; needs --rig; "
    "reconnects by itself",
    check=_check,
    open=_open,
    libraries=("qtm_rt",),
    extra="mocap",
    rig_field="address",
    rig_needs="an address (HOST[:PORT] of QTM)",
    option_help="of qualisys: frames=allframes (default), frequency:N or frequencydivisor:N",
)

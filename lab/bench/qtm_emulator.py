"""A QTM real-time server: the RT protocol on 127.0.0.1, moving 6DOF bodies, faults.

For the qualisys source's tests and ``fleet bench qualisys``.

The details are in docs/runtime.md, "The QTM emulator".
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import struct
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

from fleet.node.closing import Closing

if TYPE_CHECKING:
    from typing_extensions import Self  # typing.Self from Python 3.11

ERROR, COMMAND, XML, DATA, NO_MORE_DATA, C3D, EVENT, DISCOVER, QTM_FILE = range(9)
COMPONENT_6D, COMPONENT_6D_EULER = 5, 6
WELCOME = "QTM RT Interface connected"

_HEADER = struct.Struct("<II")  # size, type
_DATA_HEADER = struct.Struct("<qII")  # timestamp us, frame number, component count
_6D_HEADER = struct.Struct("<IHH")  # body count, 2D drop rate, out-of-sync rate
_BODY_6D = struct.Struct("<12f")  # x y z, 9 matrix elements
_BODY_6D_EULER = struct.Struct("<6f")  # x y z, 3 angles


@dataclass(frozen=True)
class Pose:
    """A body's pose in QTM's frame: mm and rad; ``tilt`` (rad) rolls it about its own x axis
    and pitches it about its y axis by that much, to show the heading survives it."""

    x: float
    y: float
    z: float = 0.0
    yaw: float = 0.0
    tilt: float = 0.0


Motion = Callable[[int, float], Sequence[Pose | None]]  # (frame, seconds) -> pose per body
Corruption = Literal["truncate", "bad-type"]
Matrix = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]

Z_UP: Matrix = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
"""The lab's own frame: x, y on the floor, z up (Qualisys, a Z-up Vicon)."""
Y_UP: Matrix = ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, -1.0, 0.0))
"""A Y-up system (OptiTrack's default): mocap (x, y, z) = lab (x, z, -y), right-handed."""
MIRROR_Y: Matrix = ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, 1.0))
"""A left-handed system: mocap y = lab -y."""


def _smooth(u: float) -> float:
    """0 -> 1 over u in [0, 1], at rest at both ends."""
    u = min(max(u, 0.0), 1.0)
    return 0.5 - 0.5 * math.cos(math.pi * u)


@dataclass
class GuidedMotion:
    """A body that does what ``fleet check-rig`` asks, in the lab frame (mm, rad): at rest at
    ``start`` for ``rest`` s, pushed ``distance`` mm along +x over ``move`` s, at rest, pushed
    along +y, at rest, turned counter-clockwise (seen from above) by ``angle``, then at rest
    for good. The script's clock starts at its first call (the first frame a client gets), so
    a client that connects late misses nothing. ``others`` are more bodies, standing still."""

    start: Pose = Pose(500.0, -300.0, 0.0, yaw=0.3)
    distance: float = 400.0
    angle: float = math.radians(60.0)
    move: float = 0.6
    rest: float = 1.0
    others: Sequence[Pose | None] = ()
    _t0: float | None = None

    def pose(self, t: float) -> Pose:
        """The body at ``t`` s into the script."""
        period = self.rest + self.move
        sx = _smooth((t - self.rest) / self.move)
        sy = _smooth((t - self.rest - period) / self.move)
        sr = _smooth((t - self.rest - 2 * period) / self.move)
        p = self.start
        return Pose(
            p.x + self.distance * sx,
            p.y + self.distance * sy,
            p.z,
            yaw=p.yaw + self.angle * sr,
            tilt=p.tilt,
        )

    @property
    def duration(self) -> float:
        """s from the first frame to the end of the turn, and the rest after it."""
        return 3 * (self.rest + self.move) + self.rest

    def __call__(self, frame: int, seconds: float) -> list[Pose | None]:
        if self._t0 is None:
            self._t0 = seconds
        return [self.pose(seconds - self._t0), *self.others]


def transform(pose: Pose, axes: Matrix) -> tuple[list[float], list[float]]:
    """A lab pose in the mocap frame ``axes``: position (mm) and rotation matrix (column by
    column)."""
    lab = rotation(pose)  # column-major
    r = [[lab[c * 3 + row] for c in range(3)] for row in range(3)]
    position = [sum(axes[i][j] * (pose.x, pose.y, pose.z)[j] for j in range(3)) for i in range(3)]
    ar = [[sum(axes[i][k] * r[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
    m = [[sum(ar[i][k] * axes[j][k] for k in range(3)) for j in range(3)] for i in range(3)]
    return position, [m[row][c] for c in range(3) for row in range(3)]


def packet(kind: int, payload: bytes) -> bytes:
    return _HEADER.pack(_HEADER.size + len(payload), kind) + payload


def string_packet(kind: int, text: str) -> bytes:
    return packet(kind, text.encode() + b"\0")


def rotation(pose: Pose) -> list[float]:
    """R = Rz(yaw) Ry(tilt) Rx(tilt), column by column (r11, r21, r31, r12, ...)."""
    cz, sz = math.cos(pose.yaw), math.sin(pose.yaw)
    ct, st = math.cos(pose.tilt), math.sin(pose.tilt)
    rows = [
        [cz * ct, cz * st * st - sz * ct, cz * st * ct + sz * st],
        [sz * ct, sz * st * st + cz * ct, sz * st * ct - cz * st],
        [-st, ct * st, ct * ct],
    ]
    return [rows[r][c] for c in range(3) for r in range(3)]


def component(
    kind: int,
    poses: Sequence[Pose | None],
    *,
    truncate: bool = False,
    axes: Matrix = Z_UP,
) -> bytes:
    """A 6D (or 6D Euler) component of these bodies; ``truncate`` leaves the last body out
    while the count still includes it. ``axes`` moves 6D poses into another mocap frame
    (:func:`transform`); 6D Euler angles stay the lab's."""
    body = _BODY_6D if kind == COMPONENT_6D else _BODY_6D_EULER
    blobs = []
    for pose in poses:
        if pose is None:
            blobs.append(body.pack(*[math.nan] * (body.size // 4)))  # not tracked
        elif kind == COMPONENT_6D and axes != Z_UP:
            position, matrix = transform(pose, axes)
            blobs.append(body.pack(*position, *matrix))
        elif kind == COMPONENT_6D:
            blobs.append(body.pack(pose.x, pose.y, pose.z, *rotation(pose)))
        else:
            angles = (math.degrees(pose.tilt), math.degrees(pose.tilt), math.degrees(pose.yaw))
            blobs.append(body.pack(pose.x, pose.y, pose.z, *angles))
    if truncate and blobs:
        blobs.pop()
    payload = _6D_HEADER.pack(len(poses), 0, 0) + b"".join(blobs)
    return _HEADER.pack(_HEADER.size + len(payload), kind) + payload


def data_packet(timestamp_us: int, frame: int, components: Iterable[bytes]) -> bytes:
    parts = list(components)
    return packet(DATA, _DATA_HEADER.pack(timestamp_us, frame, len(parts)) + b"".join(parts))


def parameters_xml(names: Sequence[str], version: str = "1.25") -> str:
    rest = (
        '<Color R="255" G="0" B="0"/><MaximumResidual>10</MaximumResidual>'
        "<MinimumMarkersInBody>3</MinimumMarkersInBody><BoneLengthTolerance>5"
        '</BoneLengthTolerance><Filter Preset="No filter"/><Points><Point X="0" Y="0" Z="0" '
        'Virtual="0" PhysicalId="0" Name="a"/></Points><Data_origin>0</Data_origin>'
    )
    bodies = "".join(
        f"<Body><Name>{name}</Name><Enabled>true</Enabled>{rest}</Body>" for name in names
    )
    euler = "<Euler><First>Roll</First><Second>Pitch</Second><Third>Yaw</Third></Euler>"
    return (
        f'<?xml version="1.0" encoding="utf-8"?>\n<QTM_Parameters_Ver_{version}>'
        f"<The_6D>{bodies}{euler}</The_6D></QTM_Parameters_Ver_{version}>"
    )


class QtmEmulator(Closing):
    """The server, on its own thread with its own asyncio loop; a context manager.

    ``bodies`` are the 6DOF body names (the parameters' order, the data's order), ``motion``
    gives their poses for each frame (None: occluded), ``rate`` is the camera frequency (Hz).
    ``port`` 0 takes a free one; :attr:`port` says which after :meth:`start`. ``axes`` is the
    mocap frame the lab poses are streamed in (default the lab's, Z-up).
    """

    def __init__(
        self,
        bodies: Sequence[str],
        motion: Motion,
        *,
        rate: float = 100.0,
        port: int = 0,
        axes: Matrix = Z_UP,
    ) -> None:
        self.bodies = list(bodies)
        self.motion = motion
        self.rate = rate
        self.port = port
        self.axes = axes
        self._corrupt: dict[int, Corruption] = {}
        self.holding = False  # True: no frames go out (a measurement stopped), links stay up
        self.commands: list[str] = []  # every command received, in order
        self.connections = 0  # clients accepted so far
        self.frames_sent = 0
        self._lock = threading.Lock()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server: asyncio.Server | None = None
        self._writers: set[asyncio.StreamWriter] = set()
        self._clients: set[asyncio.Task[None]] = set()
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._stopped: asyncio.Event | None = None
        self._t0 = 0.0

    # --- the test's side -------------------------------------------------------------------

    def start(self) -> Self:
        self._thread = threading.Thread(
            target=asyncio.run, args=(self._main(),), daemon=True, name="qtm-emulator"
        )
        self._thread.start()
        if not self._ready.wait(5.0):
            raise RuntimeError("QtmEmulator: the server did not start")
        return self

    def drop(self) -> None:
        """Close every client connection, as a QTM that restarts or a cable pulled; the server
        goes on accepting."""
        loop = self._loop
        if loop is not None:
            loop.call_soon_threadsafe(self._close_clients)

    def corrupt(self, frame: int, how: Corruption = "truncate") -> None:
        """Send frame number ``frame`` malformed, once (to the first client that gets it)."""
        with self._lock:
            self._corrupt[frame] = how

    def current_frame(self) -> int:
        """The camera frame number due now."""
        return self._now_frame()

    def received(self, prefix: str) -> list[str]:
        with self._lock:
            return [c for c in self.commands if c.lower().startswith(prefix.lower())]

    def close(self) -> None:
        loop, stopped = self._loop, self._stopped
        if loop is not None and stopped is not None:
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(stopped.set)
        if self._thread is not None:
            self._thread.join(5.0)

    def __enter__(self) -> Self:
        return self.start()

    # --- the server ------------------------------------------------------------------------

    async def _main(self) -> None:
        self._stopped = asyncio.Event()
        self._server = await asyncio.start_server(self._client, "127.0.0.1", self.port)
        self.port = int(self._server.sockets[0].getsockname()[1])
        self._t0 = time.monotonic()
        self._loop = asyncio.get_running_loop()
        self._ready.set()
        async with self._server:
            await self._stopped.wait()
            self._close_clients()
            if self._clients:  # let them see the close, rather than cancel them at exit
                await asyncio.wait(set(self._clients), timeout=1.0)

    def _close_clients(self) -> None:
        for writer in list(self._writers):
            writer.close()
        self._writers.clear()

    def _frame(self, k: int, kind: int) -> bytes:
        poses = self.motion(k, k / self.rate)
        with self._lock:
            how = self._corrupt.pop(k, None)
        timestamp = round(k * 1e6 / self.rate) + 1_000_000  # QTM's clock did not start at 0
        part = component(kind, poses, truncate=how == "truncate", axes=self.axes)
        if how == "bad-type":
            part = part[:4] + struct.pack("<I", 99) + part[8:]
        return data_packet(timestamp, k, [part])

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        if task is not None:
            self._clients.add(task)
            task.add_done_callback(self._clients.discard)
        self._writers.add(writer)
        self.connections += 1
        version = "1.25"
        streaming: asyncio.Task[None] | None = None
        try:
            writer.write(string_packet(COMMAND, WELCOME))
            while True:
                header = await reader.readexactly(_HEADER.size)
                size, kind = _HEADER.unpack(header)
                payload = await reader.readexactly(size - _HEADER.size)
                if kind != COMMAND:
                    writer.write(string_packet(ERROR, "Only commands are understood here"))
                    continue
                command = payload.rstrip(b"\0").decode()
                with self._lock:
                    self.commands.append(command)
                words = command.split()
                verb = words[0].lower() if words else ""
                args = [w.lower() for w in words[1:]]
                if verb == "version" and args:
                    if args[0].startswith("1."):
                        version = words[1]
                        writer.write(string_packet(COMMAND, f"Version set to {version}"))
                    else:
                        writer.write(string_packet(ERROR, "Version NOT supported"))
                elif verb == "qtmversion":
                    writer.write(string_packet(COMMAND, "QTM Version is 2024.1 (emulator)"))
                elif verb == "byteorder":
                    writer.write(string_packet(COMMAND, "Byte order is little endian"))
                elif verb == "getparameters" and args and set(args) <= {"6d", "all"}:
                    writer.write(string_packet(XML, parameters_xml(self.bodies, version)))
                elif verb == "getcurrentframe" and args in (["6d"], ["6deuler"]):
                    kind6 = COMPONENT_6D if args == ["6d"] else COMPONENT_6D_EULER
                    writer.write(self._frame(self._now_frame(), kind6))
                elif verb == "streamframes" and args == ["stop"]:
                    if streaming is not None:
                        streaming.cancel()
                        streaming = None
                elif verb == "streamframes" and len(args) == 2 and args[1] in ("6d", "6deuler"):
                    every = self._every(args[0])
                    if every is None:
                        writer.write(string_packet(ERROR, f"Parse error: {args[0]}"))
                        continue
                    if streaming is not None:
                        streaming.cancel()
                    kind6 = COMPONENT_6D if args[1] == "6d" else COMPONENT_6D_EULER
                    streaming = asyncio.ensure_future(self._stream(writer, every, kind6))
                else:
                    writer.write(string_packet(ERROR, "Parse error"))
        except (asyncio.IncompleteReadError, ConnectionError, OSError):
            pass
        finally:
            if streaming is not None:
                streaming.cancel()
            self._writers.discard(writer)
            writer.close()

    def _every(self, frames: str) -> int | None:
        """Send every N-th camera frame, for ``AllFrames``, ``Frequency:F``,
        ``FrequencyDivisor:N``."""
        kind, _, n = frames.partition(":")
        if kind == "allframes" and not n:
            return 1
        if not n.isdigit() or int(n) < 1:
            return None
        if kind == "frequencydivisor":
            return int(n)
        if kind == "frequency":
            return max(1, round(self.rate / int(n)))
        return None

    def _now_frame(self) -> int:
        return int((time.monotonic() - self._t0) * self.rate)

    async def _stream(self, writer: asyncio.StreamWriter, every: int, kind: int) -> None:
        k = self._now_frame() + 1
        k += -k % every
        while not writer.is_closing():
            delay = self._t0 + k / self.rate - time.monotonic()
            if delay > 0:
                await asyncio.sleep(delay)
            if writer.is_closing():
                return
            if self.holding:
                k += every
                continue
            writer.write(self._frame(k, kind))
            self.frames_sent += 1
            k += every
            if self._now_frame() > k + 10 * every:  # fell far behind: skip, as QTM would
                k = self._now_frame() - self._now_frame() % every + every

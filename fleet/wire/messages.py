"""Messages of the fleet protocol: msgspec Structs, encoded as msgpack maps.

Field names travel on the wire, so any msgpack client can read them; every message carries
``schema`` (the protocol version) and new fields get defaults, so that old and new processes
still talk. Decoding validates: a frame with a non-finite coordinate in a body marked valid, a
command with a non-finite velocity or an unknown body kind is a ``msgspec.ValidationError``,
which receivers count and drop (``Inbox``) instead of acting on it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Generic, Literal, TypeVar

import msgspec

SCHEMA = 1
ENCODING = "application/msgpack"  # stated in each sample's Zenoh encoding field

Kind = Literal["robot", "target"]
Status = Literal[
    "ok", "stale", "missing", "invalid", "no_targets", "fault", "stopped", "estopped", "inactive"
]
ZeroReason = Literal[
    "disarmed", "estopped", "no_agent", "timeout", "malformed", "stopping", "link", ""
]
"""Why a guard sends zero to its base ("" while it passes the agent's commands on); "link":
nothing heard from the e-stop latch for ``--link-timeout`` (the guard's deadman)."""


def _finite(owner: str, **values: float) -> None:
    """Raise naming the first value that is not finite. The callers test the sum of their
    values first (one addition each, where this call builds a dict): a NaN or an infinity makes
    the sum non-finite, and a sum that overflowed from finite values passes here."""
    for name, value in values.items():
        if not math.isfinite(value):
            raise ValueError(f"{owner}.{name} must be finite, got {value}")


class Body(msgspec.Struct, frozen=True, kw_only=True):
    """One tracked body; an occluded body is ``valid = false`` (its numbers may be NaN)."""

    id: str
    kind: Kind
    x: float  # m, world frame
    y: float  # m
    yaw: float = 0.0  # rad, heading from +x
    valid: bool = True
    # m, the std dev of an estimated position (a tracker's view); 0 for a measured body
    # (mocap, the sim's truth). Added later, so defaulted and last.
    sigma: float = 0.0

    def __post_init__(self) -> None:
        if self.valid and not math.isfinite(self.x + self.y + self.yaw + self.sigma):
            _finite("body", x=self.x, y=self.y, yaw=self.yaw, sigma=self.sigma)
        if self.sigma < 0.0:
            raise ValueError(f"body.sigma must be >= 0, got {self.sigma}")


class Frame(msgspec.Struct, frozen=True, kw_only=True):
    """``fleet/{fleet}/mocap/frame`` (and ``sim/truth``): every body at one mocap tick."""

    seq: int
    stamp: float  # s, mocap (or simulation) time of the tick
    bodies: list[Body]
    sent: float = 0.0  # s, wall clock (time.time()) when published: latency measurements
    schema: int = SCHEMA
    mocap_frame: int = -1  # the mocap system's own frame number (QTM's); -1 when it gives none
    # The robots in the formation (agent and guard alive, armed, valid in mocap), as the bridge
    # sees them; None (older bridges, sim/truth): every robot of the team.
    active: list[str] | None = None
    # The hash of the bridge's fleet file (fleet.config.digest.team_hash); "" when it has none
    # (no --team, older bridges, sim/truth).
    team_hash: str = ""

    def __post_init__(self) -> None:
        if not math.isfinite(self.stamp + self.sent):
            _finite("frame", stamp=self.stamp, sent=self.sent)


class FrameHead(msgspec.Struct, frozen=True, kw_only=True):
    """A :class:`Frame` read for its ``seq`` and ``stamp`` only (its bodies skipped): what a
    guard needs of the frames to bound the commands it passes."""

    seq: int
    stamp: float


class Command(msgspec.Struct, frozen=True, kw_only=True):
    """``fleet/{fleet}/robots/{id}/cmd``: the unicycle command computed from ``frame_seq``."""

    seq: int
    stamp: float  # s, the stamp of the frame it was computed from
    frame_seq: int  # -1 for a stop sent without a frame (stale inputs, shutdown)
    v: float  # m/s
    w: float  # rad/s
    sent: float = 0.0  # s, wall clock when published
    schema: int = SCHEMA

    def __post_init__(self) -> None:
        if not math.isfinite(self.stamp + self.v + self.w + self.sent):
            _finite("cmd", stamp=self.stamp, v=self.v, w=self.w, sent=self.sent)


class Telemetry(msgspec.Struct, frozen=True, kw_only=True):
    """``fleet/{fleet}/robots/{id}/telemetry``: the agent's internals for one frame."""

    robot: str
    seq: int
    frame_seq: int
    stamp: float
    status: Status
    reason: str = ""
    v: float = 0.0
    w: float = 0.0
    u: tuple[float, float] = (0.0, 0.0)
    s: float = 0.0
    g: tuple[float, float] = (0.0, 0.0)
    desired: tuple[float, float] = (0.0, 0.0)
    center: tuple[float, float] = (0.0, 0.0)
    a_rot: float = 0.0
    pid_p: tuple[float, float] = (0.0, 0.0)
    pid_i: tuple[float, float] = (0.0, 0.0)
    pid_d: tuple[float, float] = (0.0, 0.0)
    compute_us: float = 0.0
    dropped: int = 0  # malformed messages this agent has dropped so far
    sent: float = 0.0
    schema: int = SCHEMA
    # The safety filter (added later, so defaulted and last: old and new processes still talk).
    safety_active: bool = False  # the filter changed the law's command
    safety_infeasible: bool = False  # no command met every constraint: the least violation
    safety_dv: float = 0.0  # m/s, the filter's correction of v
    safety_dw: float = 0.0  # rad/s, the filter's correction of w
    team_hash: str = ""  # the hash of the agent's fleet file (fleet.config.digest); "": unknown
    safety_slack: float = 0.0  # m/s, the largest constraint violation the filter chose


class EStop(msgspec.Struct, frozen=True, kw_only=True):
    """``fleet/{fleet}/estop``: engage (``engaged``) or release a latched stop.

    ``robots`` empty means every robot. Released (``fleet go``), the robots are armed. Each
    guard holds the resulting state of its own robot (:class:`GuardState`)."""

    seq: int  # increasing per sender (``fleet stop/go`` use the wall clock in ns)
    stamp: float  # s, wall clock of the operator's decision
    engaged: bool
    robots: list[str] = []
    why: str = ""
    sent: float = 0.0
    schema: int = SCHEMA

    def __post_init__(self) -> None:
        _finite("estop", stamp=self.stamp, sent=self.sent)


class GuardState(msgspec.Struct, frozen=True, kw_only=True):
    """``fleet/{fleet}/robots/{id}/guard``: what a robot's guard holds and does.

    Published on every change (and at 1 Hz), and answered to a query on the same key, so a
    late joiner learns it. A guard starts disarmed."""

    robot: str
    armed: bool
    why: str = ""  # the operator's text of the last e-stop or go, or "guard started"
    estop_seq: int = -1  # the last EStop applied; -1 for none
    zero: ZeroReason = "disarmed"  # why the base gets zero now ("" when it drives)
    agent_alive: bool = False
    v: float = 0.0  # the last command sent to the base
    w: float = 0.0
    forwarded: int = 0  # agent commands passed on
    zeros: int = 0  # zero commands sent
    dropped: int = 0  # malformed messages dropped
    excess: int = 0  # agent commands received above the output rate (replaced before sent)
    sent: float = 0.0
    schema: int = SCHEMA
    team_hash: str = ""  # the hash of the guard's fleet file (fleet.config.digest); "": unknown
    # The guard as the last line (added later, so defaulted and last).
    clamped: int = 0  # agent commands clamped to the robot's v_max / w_max
    refused: int = 0  # agent commands refused: their frame_seq or stamp ran ahead of the frames
    link: bool = False  # the e-stop latch is heard (the deadman holds while False and armed)
    # Wall s of the guard's clock loop's last turn (sent - clock > 0.5 s: the loop is stuck,
    # fleet status says HUNG); 0.0 from a guard older than the field.
    clock: float = 0.0


class Latch(msgspec.Struct, frozen=True, kw_only=True):
    """``fleet/{fleet}/estop/latch``: the latched e-stop state, put by the latch holder (``fleet
    router``) at :data:`LATCH_RATE` Hz, and answered to a query on the same key.

    ``stops`` holds, for every robot, the newest :class:`EStop` that names it (or every robot):
    the newest all-robots one, and each robot-named one newer than it. A guard takes its own
    robot's (:meth:`for_robot`); hearing no latch for ``--link-timeout`` is its deadman."""

    fleet: str
    stops: list[EStop] = []
    seq: int = 0  # the holder's heartbeat count, from 1
    holder: str = ""  # the holder's Zenoh id: a new one after a router restart
    sent: float = 0.0  # s, wall clock
    schema: int = SCHEMA

    def for_robot(self, robot: str) -> EStop | None:
        """The newest stop or go that names ``robot`` (or every robot), or None."""
        best: EStop | None = None
        for stop in self.stops:
            if (not stop.robots or robot in stop.robots) and (best is None or stop.seq > best.seq):
                best = stop
        return best


LATCH_RATE = 20.0  # Hz, the latch holder's heartbeat


class Scan(msgspec.Struct, frozen=True, kw_only=True):
    """``fleet/{fleet}/robots/{id}/scan``: one sweep of a robot's planar range sensor.

    Beam ``k`` points at ``yaw + angle_min + k * angle_increment`` (rad, world frame) from the
    sensor at (``x``, ``y``); ``ranges[k]`` is its first return in m, ``inf`` for none (nothing
    within ``range_max``, or nearer than ``range_min``). A NaN range is refused."""

    robot: str
    seq: int
    stamp: float  # s, sensor (or simulation) time of the sweep
    x: float  # m, the sensor's pose in the world frame
    y: float  # m
    yaw: float  # rad
    angle_min: float  # rad, the first beam's angle from the sensor's heading
    angle_increment: float  # rad, > 0, counter-clockwise
    range_min: float  # m
    range_max: float  # m
    ranges: list[float]
    sent: float = 0.0  # s, wall clock when published
    schema: int = SCHEMA

    def __post_init__(self) -> None:
        pose = self.x + self.y + self.yaw
        beams = self.angle_min + self.angle_increment + self.range_min + self.range_max
        if not math.isfinite(self.stamp + pose + beams + self.sent):
            _finite(
                "scan",
                stamp=self.stamp,
                x=self.x,
                y=self.y,
                yaw=self.yaw,
                angle_min=self.angle_min,
                angle_increment=self.angle_increment,
                range_min=self.range_min,
                range_max=self.range_max,
                sent=self.sent,
            )
        if not self.angle_increment > 0.0:
            raise ValueError(f"scan.angle_increment must be > 0, got {self.angle_increment}")
        if not 0.0 <= self.range_min < self.range_max:
            raise ValueError(
                f"scan needs 0 <= range_min < range_max, got {self.range_min}, {self.range_max}"
            )
        if any(map(math.isnan, self.ranges)):
            raise ValueError(f"scan.ranges[{_first_nan(self.ranges)}] must not be NaN")


def _first_nan(values: list[float]) -> int:
    return next(k for k, v in enumerate(values) if math.isnan(v))


class Track(msgspec.Struct, frozen=True, kw_only=True):
    """One tracked target in a :class:`Tracks`: its state and its position's covariance.

    ``cov`` is the symmetric 2x2 position covariance as ``[xx, xy, yy]`` (m^2): positive
    ``xx`` and ``yy`` and ``xx * yy >= xy^2``."""

    id: int  # the tracker's own id, unique per tracker and never reused
    x: float  # m, world frame
    y: float  # m
    vx: float  # m/s
    vy: float  # m/s
    cov: tuple[float, float, float]  # m^2: xx, xy, yy

    def __post_init__(self) -> None:
        xx, xy, yy = self.cov
        if not math.isfinite(self.x + self.y + self.vx + self.vy + xx + xy + yy):
            _finite("track", x=self.x, y=self.y, vx=self.vx, vy=self.vy, xx=xx, xy=xy, yy=yy)
        if not (xx > 0.0 and yy > 0.0 and xx * yy >= xy * xy):
            raise ValueError(f"track.cov must be positive definite, got {list(self.cov)}")


class Tracks(msgspec.Struct, frozen=True, kw_only=True):
    """``fleet/{fleet}/robots/{id}/tracks``: the targets a robot's tracker follows, at the
    stamp of the scan it last took in."""

    robot: str
    seq: int
    stamp: float  # s, the time the tracks are predicted to
    tracks: list[Track]
    sent: float = 0.0
    schema: int = SCHEMA

    def __post_init__(self) -> None:
        if not math.isfinite(self.stamp + self.sent):
            _finite("tracks", stamp=self.stamp, sent=self.sent)


M = TypeVar("M", Frame, FrameHead, Command, Telemetry, EStop, GuardState, Latch, Scan, Tracks)
LogFn = Callable[[str], None]
"""Where a component says something: a logger's method (``log.warning``), or a test's list."""

_ENCODER = msgspec.msgpack.Encoder()


def encode(
    message: Frame | Command | Telemetry | EStop | GuardState | Latch | Scan | Tracks,
) -> bytes:
    return _ENCODER.encode(message)


def decoded(decoder: msgspec.msgpack.Decoder[M], payload: bytes) -> M | None:
    """``payload`` decoded, or None when it is not a well-formed message of ``decoder``'s type:
    for a listener that skips what it cannot read (:class:`Inbox` also counts it and says so)."""
    try:
        return decoder.decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError):
        return None


class Inbox(Generic[M]):
    """Decodes one message type; counts what fails and says so to ``log`` (the process's module
    logger's ``warning``) at most once per key per second; silent without ``log``.

    A payload longer than ``max_bytes`` is counted (``dropped``, and ``oversized`` of them) and
    dropped before it is decoded: decoding a well-formed 1 MB frame costs a receiver tens of ms.
    The default is the kind's limit: :attr:`MAX_FRAME_BYTES` for a :class:`Frame`, none for the
    others (their size is bounded by their fields)."""

    MAX_FRAME_BYTES = 72 * 1024
    """A frame's limit (docs/protocol.md): 500 bodies with 32-character ids, every robot of
    them in ``active``, and every other field at its longest, encode to 70,168 bytes
    (``tests/fleet/wire/test_messages.py``; 62,668 before ``Body.sigma``, under 64 KiB)."""

    def __init__(
        self,
        kind: type[M],
        log: LogFn | None = None,
        *,
        max_bytes: int | None = None,
    ) -> None:
        self._decoder: msgspec.msgpack.Decoder[M] = msgspec.msgpack.Decoder(kind)
        if max_bytes is None and kind is Frame:
            max_bytes = self.MAX_FRAME_BYTES
        if max_bytes is not None and not max_bytes > 0:
            raise ValueError(f"Inbox: max_bytes must be > 0, got {max_bytes!r}")
        self.max_bytes = max_bytes
        self.dropped = 0  # every payload dropped, the oversized ones included
        self.oversized = 0
        self._log = log
        self._last_said: dict[str, float] = {}

    def decode(self, key: str, payload: bytes) -> M | None:
        limit = self.max_bytes
        if limit is not None and len(payload) > limit:
            self.oversized += 1
            self._drop(key, f"{len(payload)} bytes, over the limit of {limit}")
            return None
        try:
            return self._decoder.decode(payload)
        except (msgspec.DecodeError, msgspec.ValidationError) as err:
            self._drop(key, str(err))
            return None

    def _drop(self, key: str, why: str) -> None:
        self.dropped += 1
        now = time.monotonic()
        if self._log is not None and now - self._last_said.get(key, -math.inf) >= 1.0:
            self._last_said[key] = now
            self._log(f"dropped malformed message on {key} ({self.dropped} so far): {why}")

"""The wire messages across versions, and what receivers drop (docs/protocol.md, "Encoding").

"Old" and "newer" processes are mimicked with local Structs laid out as such a process would
have them: the protocol promises that fields added later get defaults and that receivers
ignore fields they don't know, so both directions must decode without an error.
"""

from __future__ import annotations

import math
from typing import Any

import msgspec
import pytest

from fleet.wire.messages import (
    SCHEMA,
    Body,
    Command,
    Frame,
    GuardState,
    Inbox,
    Telemetry,
    encode,
)

# ---- an "old" process: the layout before the newest defaulted fields ----------------------


class OldBody(msgspec.Struct, frozen=True, kw_only=True):
    """A third-party tool's body: no yaw (targets have none), no valid flag."""

    id: str
    kind: str
    x: float
    y: float


class OldFrame(msgspec.Struct, frozen=True, kw_only=True):
    """A frame from before ``mocap_frame`` (and a tool that never stamps ``sent``)."""

    seq: int
    stamp: float
    bodies: list[OldBody]
    schema: int = 1


class OldCommand(msgspec.Struct, frozen=True, kw_only=True):
    seq: int
    stamp: float
    frame_seq: int
    v: float
    w: float


class OldTelemetry(msgspec.Struct, frozen=True, kw_only=True):
    robot: str
    seq: int
    frame_seq: int
    stamp: float
    status: str


# ---- a "newer" process: fields this version does not know ---------------------------------


class NewerBody(msgspec.Struct, frozen=True, kw_only=True):
    id: str
    kind: str
    x: float
    y: float
    yaw: float = 0.0
    valid: bool = True
    z: float = 0.0  # unknown here
    residual_mm: float = 0.0  # unknown here


class NewerFrame(msgspec.Struct, frozen=True, kw_only=True):
    seq: int
    stamp: float
    bodies: list[NewerBody]
    sent: float = 0.0
    schema: int = 2
    mocap_frame: int = -1
    source: str = ""  # unknown here
    latency_hint: list[float] = msgspec.field(default_factory=list)  # unknown here


class NewerCommand(msgspec.Struct, frozen=True, kw_only=True):
    seq: int
    stamp: float
    frame_seq: int
    v: float
    w: float
    sent: float = 0.0
    schema: int = 2
    priority: int = 0  # unknown here


def _frame() -> Frame:
    return Frame(
        seq=7,
        stamp=0.14,
        bodies=[
            Body(id="r1", kind="robot", x=1.0, y=-2.0, yaw=0.5),
            Body(id="t1", kind="target", x=0.25, y=0.5),
        ],
        sent=1_700_000_000.25,
        mocap_frame=1234,
    )


def test_messages_travel_as_msgpack_maps_with_field_names() -> None:
    # any msgpack client reads them by name (docs/protocol.md): not as positional arrays
    raw = msgspec.msgpack.decode(encode(_frame()))
    assert isinstance(raw, dict)
    assert set(raw) == {
        *("seq", "stamp", "bodies", "sent", "schema", "mocap_frame", "active", "team_hash")
    }
    assert raw["schema"] == SCHEMA == 1
    assert raw["bodies"][0] == {
        "id": "r1",
        "kind": "robot",
        "x": 1.0,
        "y": -2.0,
        "yaw": 0.5,
        "valid": True,
        "sigma": 0.0,
    }
    cmd = msgspec.msgpack.decode(encode(Command(seq=1, stamp=0.1, frame_seq=5, v=0.1, w=-0.2)))
    assert set(cmd) == {"seq", "stamp", "frame_seq", "v", "w", "sent", "schema"}


@pytest.mark.parametrize(
    "message",
    [
        _frame(),
        Command(seq=3, stamp=0.5, frame_seq=25, v=0.125, w=-1.5, sent=12.5),
        Telemetry(
            robot="r2", seq=4, frame_seq=25, stamp=0.5, status="stale", reason="late", a_rot=0.3
        ),
    ],
    ids=["frame", "command", "telemetry"],
)
def test_a_message_round_trips_unchanged(message: Frame | Command | Telemetry) -> None:
    decoded: Frame | Command | Telemetry | None
    if isinstance(message, Frame):
        decoded = Inbox(Frame).decode("k", encode(message))
    elif isinstance(message, Command):
        decoded = Inbox(Command).decode("k", encode(message))
    else:
        decoded = Inbox(Telemetry).decode("k", encode(message))
    assert decoded == message


def test_a_frame_from_an_old_process_gets_the_new_fields_defaults() -> None:
    old = OldFrame(
        seq=3,
        stamp=0.06,
        bodies=[
            OldBody(id="r1", kind="robot", x=1.0, y=2.0),
            OldBody(id="t", kind="target", x=0, y=0),
        ],
    )
    inbox = Inbox(Frame)
    got = inbox.decode("fleet/x/mocap/frame", msgspec.msgpack.encode(old))
    assert got == Frame(
        seq=3,
        stamp=0.06,
        bodies=[
            Body(id="r1", kind="robot", x=1.0, y=2.0, yaw=0.0, valid=True),
            Body(id="t", kind="target", x=0.0, y=0.0, yaw=0.0, valid=True),
        ],
        sent=0.0,
        schema=1,
        mocap_frame=-1,
    )
    assert inbox.dropped == 0


def test_the_protocol_documents_example_frame_decodes() -> None:
    # docs/protocol.md's outside-tool example: a plain dict, without mocap_frame
    frame = {
        "schema": 1,
        "seq": 1,
        "stamp": 0.02,
        "sent": 1_700_000_000.0,
        "bodies": [
            {"id": "r1", "kind": "robot", "x": 3.2, "y": 0.4, "yaw": 1.57, "valid": True},
            {"id": "t1", "kind": "target", "x": 0.0, "y": 0.0, "yaw": 0.0, "valid": True},
        ],
    }
    got = Inbox(Frame).decode("k", msgspec.msgpack.encode(frame))
    assert got is not None
    assert (got.seq, got.mocap_frame, [b.id for b in got.bodies]) == (1, -1, ["r1", "t1"])


def test_old_command_and_telemetry_get_the_defaults() -> None:
    cmd = Inbox(Command).decode(
        "k", msgspec.msgpack.encode(OldCommand(seq=1, stamp=0.1, frame_seq=5, v=0.1, w=0.2))
    )
    assert cmd == Command(seq=1, stamp=0.1, frame_seq=5, v=0.1, w=0.2, sent=0.0, schema=1)
    tel = Inbox(Telemetry).decode(
        "k",
        msgspec.msgpack.encode(
            OldTelemetry(robot="r1", seq=1, frame_seq=5, stamp=0.1, status="ok")
        ),
    )
    assert tel == Telemetry(robot="r1", seq=1, frame_seq=5, stamp=0.1, status="ok")
    assert (tel.a_rot, tel.u, tel.dropped, tel.reason) == (0.0, (0.0, 0.0), 0, "")
    assert tel.team_hash == ""


class OldGuardState(msgspec.Struct, frozen=True, kw_only=True):
    """A guard's state from before ``team_hash``."""

    robot: str
    armed: bool
    why: str = ""
    sent: float = 0.0


def test_an_old_guard_state_and_frame_have_no_fleet_file_hash() -> None:
    state = Inbox(GuardState).decode(
        "k", msgspec.msgpack.encode(OldGuardState(robot="r1", armed=True, why="go", sent=2.0))
    )
    assert state is not None
    assert (state.robot, state.armed, state.why, state.team_hash) == ("r1", True, "go", "")
    old = OldFrame(seq=1, stamp=0.0, bodies=[])
    frame = Inbox(Frame).decode("k", msgspec.msgpack.encode(old))
    assert frame is not None
    assert frame.team_hash == ""


def test_the_fleet_file_hash_travels_by_name_and_an_old_reader_ignores_it() -> None:
    state = GuardState(robot="r1", armed=False, team_hash="0123456789ab")
    raw = msgspec.msgpack.decode(encode(state))
    assert raw["team_hash"] == "0123456789ab"
    assert msgspec.msgpack.Decoder(OldGuardState).decode(encode(state)).robot == "r1"
    tel = Telemetry(robot="r1", seq=1, frame_seq=1, stamp=0.0, status="ok", team_hash="ab")
    assert Inbox(Telemetry).decode("k", encode(tel)) == tel
    assert msgspec.msgpack.Decoder(OldTelemetry).decode(encode(tel)).robot == "r1"


def test_a_frame_from_a_newer_process_decodes_ignoring_what_it_does_not_know() -> None:
    newer = NewerFrame(
        seq=9,
        stamp=0.18,
        bodies=[
            NewerBody(id="r1", kind="robot", x=1.0, y=2.0, yaw=0.25, z=0.1, residual_mm=0.4),
            NewerBody(id="t1", kind="target", x=-1.0, y=0.5, valid=False),
        ],
        sent=99.5,
        mocap_frame=42,
        source="qualisys",
        latency_hint=[1.0, 2.0],
    )
    inbox = Inbox(Frame)
    got = inbox.decode("k", msgspec.msgpack.encode(newer))
    assert got == Frame(
        seq=9,
        stamp=0.18,
        bodies=[
            Body(id="r1", kind="robot", x=1.0, y=2.0, yaw=0.25),
            Body(id="t1", kind="target", x=-1.0, y=0.5, valid=False),
        ],
        sent=99.5,
        schema=2,
        mocap_frame=42,
    )
    assert inbox.dropped == 0


def test_a_command_from_a_newer_process_decodes() -> None:
    newer = NewerCommand(seq=2, stamp=0.2, frame_seq=10, v=0.05, w=0.5, sent=7.0, priority=3)
    got = Inbox(Command).decode("k", msgspec.msgpack.encode(newer))
    assert got == Command(seq=2, stamp=0.2, frame_seq=10, v=0.05, w=0.5, sent=7.0, schema=2)


def test_an_old_process_reads_todays_frame() -> None:
    # the other direction: today's mocap_frame and valid mean nothing to an old reader
    old = msgspec.msgpack.Decoder(OldFrame).decode(encode(_frame()))
    assert (old.seq, old.stamp, [(b.id, b.x, b.y) for b in old.bodies]) == (
        7,
        0.14,
        [("r1", 1.0, -2.0), ("t1", 0.25, 0.5)],
    )


# ---- what receivers count and drop --------------------------------------------------------


def _frame_dict(**body: Any) -> dict[str, Any]:
    b = {"id": "r1", "kind": "robot", "x": 1.0, "y": 2.0, "yaw": 0.0, "valid": True, **body}
    return {"seq": 1, "stamp": 0.02, "sent": 0.0, "schema": 1, "bodies": [b]}


def test_an_unknown_body_kind_is_counted_and_dropped_not_raised() -> None:
    inbox = Inbox(Frame)
    payload = msgspec.msgpack.encode(_frame_dict(kind="obstacle"))
    assert inbox.decode("fleet/x/mocap/frame", payload) is None
    assert inbox.dropped == 1
    # the next good frame still decodes
    assert inbox.decode("fleet/x/mocap/frame", encode(_frame())) == _frame()
    assert inbox.dropped == 1


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("field", ["x", "y", "yaw"])
def test_a_valid_body_with_a_non_finite_number_drops_the_frame(field: str, bad: float) -> None:
    inbox = Inbox(Frame)
    assert inbox.decode("k", msgspec.msgpack.encode(_frame_dict(**{field: bad}))) is None
    assert inbox.dropped == 1


def test_an_occluded_body_may_carry_nan() -> None:
    nan = math.nan
    payload = msgspec.msgpack.encode(_frame_dict(x=nan, y=nan, yaw=nan, valid=False))
    got = Inbox(Frame).decode("k", payload)
    assert got is not None
    assert not got.bodies[0].valid
    assert math.isnan(got.bodies[0].x)


@pytest.mark.parametrize("field", ["stamp", "sent"])
def test_a_frame_with_a_non_finite_stamp_is_dropped(field: str) -> None:
    raw = _frame_dict()
    raw[field] = math.nan
    inbox = Inbox(Frame)
    assert inbox.decode("k", msgspec.msgpack.encode(raw)) is None
    assert inbox.dropped == 1


@pytest.mark.parametrize("field", ["stamp", "v", "w", "sent"])
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_a_command_with_a_non_finite_number_is_dropped(field: str, bad: float) -> None:
    raw: dict[str, Any] = {"seq": 1, "stamp": 0.1, "frame_seq": 5, "v": 0.1, "w": 0.2}
    raw[field] = bad
    inbox = Inbox(Command)
    assert inbox.decode("k", msgspec.msgpack.encode(raw)) is None
    assert inbox.dropped == 1


def test_building_a_non_finite_message_fails_at_the_sender() -> None:
    with pytest.raises(ValueError, match=r"cmd\.v must be finite"):
        Command(seq=1, stamp=0.1, frame_seq=5, v=math.nan, w=0.0)
    with pytest.raises(ValueError, match=r"body\.x must be finite"):
        Body(id="r1", kind="robot", x=math.inf, y=0.0)
    with pytest.raises(ValueError, match=r"body\.yaw must be finite"):
        Body(id="r1", kind="robot", x=1.0, y=2.0, yaw=math.nan)
    with pytest.raises(ValueError, match=r"frame\.sent must be finite"):
        Frame(seq=0, stamp=0.0, bodies=[], sent=-math.inf)


def test_finite_numbers_whose_sum_overflows_are_finite() -> None:
    # Each check adds its numbers first; 1.7e308 + 1.7e308 is inf, and each one is still fine.
    Body(id="r1", kind="robot", x=1.7e308, y=1.7e308, yaw=0.0)
    Command(seq=1, stamp=1.7e308, frame_seq=5, v=1.7e308, w=0.0)
    Frame(seq=0, stamp=1.7e308, bodies=[], sent=1.7e308)


@pytest.mark.parametrize(
    "payload",
    [
        b"",
        b"\xc1",  # a msgpack byte that is never valid
        msgspec.msgpack.encode([1, 2, 3]),  # an array, not a map
        msgspec.msgpack.encode({"seq": 1, "stamp": 0.1}),  # required fields missing
        msgspec.msgpack.encode({**_frame_dict(), "seq": "one"}),  # wrong type
        msgspec.msgpack.encode(_frame_dict(valid="yes")),
    ],
    ids=["empty", "invalid-byte", "array", "missing-fields", "wrong-type", "wrong-bool"],
)
def test_malformed_frames_are_counted_and_dropped(payload: bytes) -> None:
    inbox = Inbox(Frame)
    assert inbox.decode("k", payload) is None
    assert inbox.dropped == 1


def test_an_unknown_telemetry_status_is_dropped() -> None:
    raw = {"robot": "r1", "seq": 1, "frame_seq": 5, "stamp": 0.1, "status": "dancing"}
    inbox = Inbox(Telemetry)
    assert inbox.decode("k", msgspec.msgpack.encode(raw)) is None
    assert inbox.dropped == 1


def test_the_drop_count_adds_up_over_keys() -> None:
    inbox = Inbox(Frame)
    for key in ("a", "b", "a"):
        assert inbox.decode(key, b"\xc1") is None
    assert inbox.decode("a", encode(_frame())) is not None
    assert inbox.dropped == 3


def _widest_frame(n_bodies: int, id_chars: int = 32) -> Frame:
    """A frame of ``n_bodies`` robots with ids of ``id_chars`` characters, every one of them in
    ``active``, every number at its longest msgpack form."""
    ids = [f"{k:0{id_chars}d}" for k in range(n_bodies)]
    bodies = [Body(id=i, kind="robot", x=-123.456789, y=98.7654321, yaw=3.0) for i in ids]
    return Frame(
        seq=2**62,
        stamp=1e9 + 0.123,
        bodies=bodies,
        sent=1.8e9 + 0.5,
        mocap_frame=2**62,
        active=ids,
        team_hash="f" * 64,
    )


def test_the_frame_size_limit_covers_500_bodies() -> None:
    size = len(encode(_widest_frame(500)))
    assert size == 70_168  # the figure quoted in messages.py and docs/protocol.md
    assert size <= Inbox.MAX_FRAME_BYTES == 72 * 1024
    inbox: Inbox[Frame] = Inbox(Frame)
    assert inbox.decode("k", encode(_widest_frame(500))) == _widest_frame(500)
    assert inbox.dropped == 0


class _Spy:
    """A decoder that says whether it was asked."""

    calls = 0

    def decode(self, payload: bytes) -> None:
        self.calls += 1


def test_a_frame_over_the_limit_is_counted_and_dropped_before_decoding() -> None:
    said: list[str] = []
    inbox: Inbox[Frame] = Inbox(Frame, log=said.append)
    big = encode(_widest_frame(600))  # 84,168 bytes
    assert len(big) > Inbox.MAX_FRAME_BYTES  # well-formed, only too long
    assert inbox.decode("fleet/x/mocap/frame", big) is None
    assert (inbox.dropped, inbox.oversized) == (1, 1)
    assert said
    assert f"{len(big)} bytes, over the limit of 73728" in said[0]
    spy = _Spy()
    inbox._decoder = spy  # type: ignore[assignment]
    inbox.decode("k", big)
    assert spy.calls == 0
    assert inbox.dropped == 2
    inbox.decode("k", encode(_widest_frame(3)))
    assert spy.calls == 1


def test_only_frames_have_a_default_limit_and_a_bad_one_is_refused() -> None:
    assert Inbox(Frame).max_bytes == Inbox.MAX_FRAME_BYTES
    assert Inbox(Command).max_bytes is None
    assert Inbox(Command, max_bytes=10).decode("k", b"x" * 11) is None
    with pytest.raises(ValueError, match="max_bytes must be > 0"):
        Inbox(Frame, max_bytes=0)

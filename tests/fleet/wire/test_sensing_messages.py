"""The sensing messages (issue 26): ``Body.sigma``, ``Scan`` and ``Tracks`` on the wire, their
keys, and what receivers drop (docs/protocol.md, "Sensing")."""

from __future__ import annotations

import math
from typing import Any

import msgspec
import pytest
import zenoh

from fleet.wire import keys
from fleet.wire.messages import Body, Frame, Inbox, Scan, Track, Tracks, encode


class BodyBeforeSigma(msgspec.Struct, frozen=True, kw_only=True):
    """A body as a process from before ``sigma`` lays it out."""

    id: str
    kind: str
    x: float
    y: float
    yaw: float = 0.0
    valid: bool = True


class FrameBeforeSigma(msgspec.Struct, frozen=True, kw_only=True):
    seq: int
    stamp: float
    bodies: list[BodyBeforeSigma]


def _scan(**change: Any) -> dict[str, Any]:
    fields: dict[str, Any] = {
        "robot": "r1",
        "seq": 3,
        "stamp": 0.6,
        "x": 1.0,
        "y": -0.5,
        "yaw": 0.25,
        "angle_min": 0.0,
        "angle_increment": 2 * math.pi / 4,
        "range_min": 0.12,
        "range_max": 3.5,
        "ranges": [1.0, math.inf, 0.5, 3.25],
    }
    return {**fields, **change}


def _tracks() -> Tracks:
    return Tracks(
        robot="r2",
        seq=9,
        stamp=1.8,
        tracks=[
            Track(id=4, x=0.5, y=1.0, vx=0.1, vy=-0.05, cov=(0.0004, 0.00001, 0.0009)),
            Track(id=7, x=-1.0, y=0.0, vx=0.0, vy=0.0, cov=(0.01, 0.0, 0.01)),
        ],
        sent=1_700_000_000.5,
    )


def test_an_old_body_decodes_with_sigma_zero() -> None:
    old = FrameBeforeSigma(
        seq=1, stamp=0.02, bodies=[BodyBeforeSigma(id="t1", kind="target", x=1.0, y=2.0)]
    )
    got = Inbox(Frame).decode("k", msgspec.msgpack.encode(old))
    assert got is not None
    assert got.bodies == [Body(id="t1", kind="target", x=1.0, y=2.0)]
    assert got.bodies[0].sigma == 0.0


def test_sigma_travels_last_by_name_and_an_old_reader_ignores_it() -> None:
    frame = Frame(seq=1, stamp=0.0, bodies=[Body(id="t1", kind="target", x=1, y=2, sigma=0.03)])
    raw = msgspec.msgpack.decode(encode(frame))
    assert list(raw["bodies"][0])[-1] == "sigma"
    assert raw["bodies"][0]["sigma"] == 0.03
    old = msgspec.msgpack.Decoder(FrameBeforeSigma).decode(encode(frame))
    assert old.bodies[0].x == 1.0
    assert Inbox(Frame).decode("k", encode(frame)) == frame


@pytest.mark.parametrize("bad", [math.nan, math.inf, -0.01])
def test_a_bad_sigma_on_a_valid_body_is_refused(bad: float) -> None:
    with pytest.raises(ValueError, match=r"body\.sigma must be"):
        Body(id="t1", kind="target", x=0.0, y=0.0, sigma=bad)


def test_a_scan_round_trips_with_its_no_returns() -> None:
    scan = Scan(**_scan())
    got = Inbox(Scan).decode("k", encode(scan))
    assert got == scan
    assert got is not None
    assert got.ranges[1] == math.inf
    assert set(msgspec.msgpack.decode(encode(scan))) == {*_scan(), "sent", "schema"}


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"x": math.nan}, r"scan\.x must be finite"),
        ({"yaw": math.inf}, r"scan\.yaw must be finite"),
        ({"angle_increment": 0.0}, r"scan\.angle_increment must be > 0"),
        ({"angle_increment": -0.1}, r"scan\.angle_increment must be > 0"),
        ({"range_min": 3.5}, r"range_min < range_max"),
        ({"range_min": -0.1}, r"range_min < range_max"),
        ({"range_max": math.inf}, r"scan\.range_max must be finite"),
        ({"ranges": [1.0, math.nan]}, r"scan\.ranges\[1\] must not be NaN"),
    ],
)
def test_a_bad_scan_is_refused_in_one_line(change: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Scan(**_scan(**change))
    inbox = Inbox(Scan)
    assert inbox.decode("k", msgspec.msgpack.encode(_scan(**change))) is None
    assert inbox.dropped == 1


def test_tracks_round_trip() -> None:
    assert Inbox(Tracks).decode("k", encode(_tracks())) == _tracks()
    raw = msgspec.msgpack.decode(encode(_tracks()))
    assert raw["tracks"][0] == {
        "id": 4,
        "x": 0.5,
        "y": 1.0,
        "vx": 0.1,
        "vy": -0.05,
        "cov": [0.0004, 0.00001, 0.0009],
    }


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"vx": math.nan}, r"track\.vx must be finite"),
        ({"cov": (math.inf, 0.0, 1.0)}, r"track\.xx must be finite"),
        ({"cov": (0.0, 0.0, 1.0)}, r"track\.cov must be positive definite"),
        ({"cov": (1.0, 2.0, 1.0)}, r"track\.cov must be positive definite"),
    ],
)
def test_a_bad_track_is_refused(change: dict[str, Any], message: str) -> None:
    fields: dict[str, Any] = {"id": 1, "x": 0.0, "y": 0.0, "vx": 0.0, "vy": 0.0}
    with pytest.raises(ValueError, match=message):
        Track(**{**fields, "cov": (1.0, 0.0, 1.0), **change})
    raw = msgspec.to_builtins(_tracks())
    raw["tracks"][0] = {**fields, "cov": [1.0, 0.0, 1.0], **change}
    inbox = Inbox(Tracks)
    assert inbox.decode("k", msgspec.msgpack.encode(raw)) is None
    assert inbox.dropped == 1


def test_the_sensing_keys_are_under_their_robot() -> None:
    assert keys.scan("lab", "r1") == "fleet/lab/robots/r1/scan"
    assert keys.tracks("lab", "r1") == "fleet/lab/robots/r1/tracks"
    assert keys.view("lab", "r1") == "fleet/lab/robots/r1/view"
    assert keys.robot_of(keys.view("lab", "r3")) == "r3"
    every = zenoh.KeyExpr(keys.everything("lab"))
    every_tracks = zenoh.KeyExpr(keys.all_tracks("lab"))
    for key in (keys.scan("lab", "r1"), keys.tracks("lab", "r2"), keys.view("lab", "r1")):
        assert every.includes(zenoh.KeyExpr(key))
    assert every_tracks.includes(zenoh.KeyExpr(keys.tracks("lab", "r2")))
    assert not every_tracks.intersects(zenoh.KeyExpr(keys.scan("lab", "r2")))
    assert not every_tracks.intersects(zenoh.KeyExpr(keys.view("lab", "r2")))
    with pytest.raises(ValueError, match="robot id"):
        keys.scan("lab", "r/1")

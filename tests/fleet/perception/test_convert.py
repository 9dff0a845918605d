"""Between the perception and the wire (fleet/perception/convert.py): the known robots from a
frame, tracks out and back, fused views as bodies with their sigma."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fleet.perception.convert import (
    known_from_frame,
    sigma_of,
    target_bodies,
    tracks_message,
    views_of,
)
from fleet.perception.fuse import TrackView, fuse
from fleet.perception.tracker import TrackEstimate
from fleet.wire.messages import Body, Frame, Inbox, Tracks, encode


def test_the_known_robots_are_the_frames_valid_robots_with_their_radii() -> None:
    frame = Frame(
        seq=1,
        stamp=0.0,
        bodies=[
            Body(id="r1", kind="robot", x=1.0, y=2.0),
            Body(id="r2", kind="robot", x=math.nan, y=math.nan, valid=False),
            Body(id="r3", kind="robot", x=-1.0, y=0.5),
            Body(id="t1", kind="target", x=0.0, y=0.0),
        ],
    )
    known = known_from_frame(
        frame, {"r1": 0.105, "r2": 0.105, "r3": 0.2}, np.empty((0, 4)), np.empty((0, 3))
    )
    assert known.robots.tolist() == [[1.0, 2.0, 0.105], [-1.0, 0.5, 0.2]]


def test_tracks_go_out_confirmed_only_and_come_back_as_views() -> None:
    P = np.diag([0.01, 0.02, 0.3, 0.3])
    P[0, 1] = P[1, 0] = 0.005
    estimates = [
        TrackEstimate(3, np.array([1.0, 2.0, 0.1, -0.2]), P, True),
        TrackEstimate(4, np.array([0.0, 0.0, 0.0, 0.0]), P, False),
    ]
    message = tracks_message("r2", 7, 1.4, estimates)
    decoded = Inbox(Tracks).decode("k", encode(message))
    assert decoded == message
    assert decoded is not None
    assert [t.id for t in decoded.tracks] == [3]
    (view,) = views_of(decoded)
    assert view.sources == ("r2",)
    assert np.allclose(view.xy, [1.0, 2.0])
    assert np.allclose(view.v, [0.1, -0.2])
    assert np.allclose(view.P, P[:2, :2])


def test_fused_views_become_target_bodies_with_their_worst_axis_sigma() -> None:
    P = np.diag([0.03**2, 0.01**2])
    views = fuse([[TrackView(np.array([1.0, 1.0]), np.zeros(2), P, ("r1",))]])
    (body,) = target_bodies(views)
    assert (body.id, body.kind, body.x, body.y) == ("e0", "target", 1.0, 1.0)
    assert body.sigma == pytest.approx(0.03)
    assert sigma_of(np.array([[0.02, 0.01], [0.01, 0.02]])) == pytest.approx(math.sqrt(0.03))

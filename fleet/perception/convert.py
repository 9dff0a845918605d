"""Between the perception's values and the wire's messages: the known bodies from a frame, a
tracker's estimates as ``Tracks``, a teammate's ``Tracks`` as views to fuse, and fused views as
a view ``Frame``'s target bodies with their ``sigma`` (docs/sensing.md)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from fleet.control.types import FloatArray
from fleet.perception.detect import Known
from fleet.perception.fuse import TrackView
from fleet.perception.tracker import TrackEstimate
from fleet.wire.messages import Body, Frame, Track, Tracks


def known_from_frame(
    frame: Frame, radii: Mapping[str, float], walls: FloatArray, obstacles: FloatArray
) -> Known:
    """What the detector drops: every valid robot body of ``frame`` as a disc of its radius
    from ``radii`` (m, by robot id; a robot not in it is left out), and the map's ``walls``
    (m, 4) and ``obstacles`` (k, 3)."""
    discs = [
        (b.x, b.y, radii[b.id])
        for b in frame.bodies
        if b.kind == "robot" and b.valid and b.id in radii
    ]
    return Known(robots=np.array(discs).reshape(-1, 3), walls=walls, obstacles=obstacles)


def tracks_message(
    robot: str, seq: int, stamp: float, estimates: Sequence[TrackEstimate]
) -> Tracks:
    """The confirmed ``estimates`` as the ``Tracks`` a tracker publishes."""
    return Tracks(
        robot=robot,
        seq=seq,
        stamp=stamp,
        tracks=[
            Track(
                id=e.id,
                x=float(e.x[0]),
                y=float(e.x[1]),
                vx=float(e.x[2]),
                vy=float(e.x[3]),
                cov=(float(e.P[0, 0]), float(e.P[0, 1]), float(e.P[1, 1])),
            )
            for e in estimates
            if e.confirmed
        ],
    )


def views_of(message: Tracks) -> list[TrackView]:
    """A robot's ``Tracks`` as views to fuse, each with that robot as its source."""
    return [
        TrackView(
            np.array([t.x, t.y]),
            np.array([t.vx, t.vy]),
            np.array([[t.cov[0], t.cov[1]], [t.cov[1], t.cov[2]]]),
            (message.robot,),
        )
        for t in message.tracks
    ]


def sigma_of(P: FloatArray) -> float:
    """The std dev (m) a body carries for position covariance ``P`` (2, 2): along its worst
    axis, the square root of the largest eigenvalue (conservative for the safety margin)."""
    return float(np.sqrt(np.linalg.eigvalsh(P)[-1]))


def target_bodies(views: Sequence[TrackView], prefix: str = "e") -> list[Body]:
    """Fused views as target bodies ``{prefix}0``, ``{prefix}1``, ... with their ``sigma``:
    what a robot's view frame carries instead of the mocap's targets."""
    return [
        Body(
            id=f"{prefix}{k}",
            kind="target",
            x=float(v.xy[0]),
            y=float(v.xy[1]),
            sigma=sigma_of(v.P),
        )
        for k, v in enumerate(views)
    ]

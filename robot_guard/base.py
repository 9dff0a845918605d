"""The guard's writers to the base: a msgpack ``Command`` on ``robots/{id}/base`` and, for a ROS 2
robot, ``cmd_vel`` (:mod:`fleet.wire.ros2`; a TurtleBot3 keeps its last cmd_vel, so the guard's
steady rate and its zeros are what stop it), on the fleet's session or, with ``--ros2-connect``,
on a session of its own. rosbags (the CDR encoding) is imported only when ROS 2 output is on.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import zenoh

from fleet.node.zsession import zenoh_config
from fleet.wire.messages import ENCODING, Command, encode
from robot_guard.node import BaseSink

if TYPE_CHECKING:
    from fleet.wire.ros2 import KeyFormat

log = logging.getLogger(__name__)


class Ros2Out(NamedTuple):
    """Where and how the guard also sends the base command as ROS 2 cmd_vel."""

    namespace: str
    stamped: bool = False
    key_format: KeyFormat = "bridge"
    domain: int = 0
    frame_id: str = ""
    connect: str | None = None  # the robot's own Zenoh router for cmd_vel (None: the fleet's)


def base_writer(
    session: zenoh.Session, extra: contextlib.ExitStack, key: str, ros2: Ros2Out | None
) -> BaseSink:
    """Declare the publisher on the base's ``key`` (and the ROS 2 one, :func:`ros2_sender`),
    undeclared by ``extra``; the function that sends (v, w, frame_seq, stamp) to both, each
    ``Command`` numbered from 1 and stamped with the wall time it was sent."""
    base_pub = extra.enter_context(
        session.declare_publisher(key, encoding=zenoh.Encoding(ENCODING))
    )
    ros_put = ros2_sender(session, ros2, extra)
    sent = 0

    def to_base(v: float, w: float, frame_seq: int, stamp: float) -> None:
        nonlocal sent
        sent += 1
        wall = time.time()
        base_pub.put(
            encode(Command(seq=sent, stamp=stamp, frame_seq=frame_seq, v=v, w=w, sent=wall))
        )
        if ros_put is not None:
            ros_put(v, w, wall)

    return to_base


def ros2_sender(
    session: zenoh.Session, ros2: Ros2Out | None, extra: contextlib.ExitStack
) -> Callable[[float, float, float], None] | None:
    """A function that puts (v, w, wall time) as cmd_vel, or None without ROS 2 output; on
    the fleet's ``session``, or with ``ros2.connect`` on a session of its own, a client of the
    robot's own router (plain: a loopback link on the robot, out of the fleet's network).

    rosbags is imported here, only when a robot needs it."""
    if ros2 is None:
        return None
    from fleet.wire.ros2 import CDR_ENCODING, encode_cmd_vel

    key = ros2_key(ros2)
    local = ros2_config(ros2)
    if local is not None:
        session = extra.enter_context(zenoh.open(local))
    pub = extra.enter_context(session.declare_publisher(key, encoding=zenoh.Encoding(CDR_ENCODING)))
    where = f" through {ros2.connect}" if ros2.connect is not None else ""
    log.info(f"ROS 2 cmd_vel on {key}{where}")

    def put(v: float, w: float, wall: float) -> None:
        pub.put(encode_cmd_vel(v, w, stamped=ros2.stamped, stamp=wall, frame_id=ros2.frame_id))

    return put


def ros2_key(ros2: Ros2Out) -> str:
    """The Zenoh key the guard puts cmd_vel on (rosbags, for the CDR encoding, imported here)."""
    from fleet.wire.ros2 import cmd_vel_key

    return cmd_vel_key(
        ros2.namespace, stamped=ros2.stamped, key_format=ros2.key_format, domain=ros2.domain
    )


def ros2_config(ros2: Ros2Out) -> zenoh.Config | None:
    """The config of the guard's own cmd_vel session (``--ros2-connect``), or None: cmd_vel on
    the fleet's session. ValueError (or zenoh.ZError) for an endpoint it cannot use."""
    if ros2.connect is None:
        return None
    protocol, _, address = ros2.connect.partition("/")
    if not protocol or not address:
        raise ValueError(
            f"expected PROTOCOL/HOST:PORT, e.g. tcp/127.0.0.1:7448, got {ros2.connect!r}"
        )
    return zenoh_config(mode="client", connect=[ros2.connect], multicast_scouting=False)


def ros2_line(ros2: Ros2Out | None) -> str:
    """What the guard writes to the base, for ``--dry-run``."""
    if ros2 is None:
        return "no ROS 2 cmd_vel"
    kind = "TwistStamped" if ros2.stamped else "Twist"
    where = f" through {ros2.connect}" if ros2.connect is not None else " on the fleet's session"
    return f"cmd_vel {ros2_key(ros2)} ({kind}){where}"

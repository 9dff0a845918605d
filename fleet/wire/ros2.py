"""ROS 2 velocity commands for real robots: ``cmd_vel`` as CDR, on the Zenoh key a bridge maps.

The details are in docs/hardware.md, "`fleet/wire/ros2.py`".
"""

from __future__ import annotations

from typing import Literal

from rosbags.typesys import Stores, get_typestore

KeyFormat = Literal["bridge", "rmw_zenoh"]
TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
CDR_ENCODING = "application/cdr"
# RIHS01 type hashes (rosidl), as rmw_zenoh puts them in its keys.
_TYPE_HASH = {
    TWIST: "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
    TWIST_STAMPED: "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
}
TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)


def _dds_name(msgtype: str) -> str:
    package, kind, name = msgtype.split("/")
    return f"{package}::{kind}::dds_::{name}_"


def cmd_vel_key(
    namespace: str, *, stamped: bool = False, key_format: KeyFormat = "bridge", domain: int = 0
) -> str:
    """The Zenoh key of ``/namespace/cmd_vel``; ``namespace`` "" is the root namespace."""
    topic = "/".join(p for p in (*namespace.strip("/").split("/"), "cmd_vel") if p)
    if key_format == "bridge":
        return topic
    msgtype = TWIST_STAMPED if stamped else TWIST
    return f"{domain}/{topic}/{_dds_name(msgtype)}/{_TYPE_HASH[msgtype]}"


def encode_cmd_vel(
    v: float, w: float, *, stamped: bool = False, stamp: float = 0.0, frame_id: str = ""
) -> bytes:
    """A Twist (or TwistStamped at ``stamp`` s) with linear.x = v m/s, angular.z = w rad/s."""
    types = TYPESTORE.types
    vector = types["geometry_msgs/msg/Vector3"]
    twist = types[TWIST](linear=vector(x=v, y=0.0, z=0.0), angular=vector(x=0.0, y=0.0, z=w))
    if not stamped:
        return bytes(TYPESTORE.serialize_cdr(twist, TWIST))
    sec = int(stamp // 1)
    nanosec = min(round((stamp - sec) * 1e9), 999_999_999)
    time = types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)
    header = types["std_msgs/msg/Header"](stamp=time, frame_id=frame_id)
    message = types[TWIST_STAMPED](header=header, twist=twist)
    return bytes(TYPESTORE.serialize_cdr(message, TWIST_STAMPED))


class CmdVelStopper:
    """Which commands to send on to a base that keeps its last cmd_vel: every command while the
    inputs are good; on going stale (or stopping) one zero, then nothing until good again."""

    def __init__(self) -> None:
        self._stopped = False

    def next(self, v: float, w: float, good: bool) -> tuple[float, float] | None:
        """The (v, w) to publish now, or None to stay silent."""
        if good:
            self._stopped = False
            return (v, w)
        if self._stopped:
            return None
        self._stopped = True
        return (0.0, 0.0)

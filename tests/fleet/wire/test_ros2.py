"""fleet.wire.ros2: cmd_vel keys and CDR payloads, decoded with rosbags' own deserializer."""

from __future__ import annotations

from typing import Any

import pytest

from fleet.wire.ros2 import (
    TWIST,
    TWIST_STAMPED,
    TYPESTORE,
    CmdVelStopper,
    cmd_vel_key,
    encode_cmd_vel,
)


def test_a_twist_carries_v_in_linear_x_and_w_in_angular_z() -> None:
    message: Any = TYPESTORE.deserialize_cdr(encode_cmd_vel(0.21, -1.5), TWIST)
    assert (message.linear.x, message.linear.y, message.linear.z) == (0.21, 0.0, 0.0)
    assert (message.angular.x, message.angular.y, message.angular.z) == (0.0, 0.0, -1.5)


def test_a_stamped_twist_carries_the_stamp_and_frame() -> None:
    payload = encode_cmd_vel(0.1, 0.2, stamped=True, stamp=12.25, frame_id="base_link")
    message: Any = TYPESTORE.deserialize_cdr(payload, TWIST_STAMPED)
    assert (message.header.stamp.sec, message.header.stamp.nanosec) == (12, 250_000_000)
    assert message.header.frame_id == "base_link"
    assert (message.twist.linear.x, message.twist.angular.z) == pytest.approx((0.1, 0.2))


def test_keys_for_the_ros2dds_bridge_and_for_rmw_zenoh() -> None:
    assert cmd_vel_key("tb3_1") == "tb3_1/cmd_vel"
    assert cmd_vel_key("/lab/tb3_1/") == "lab/tb3_1/cmd_vel"
    assert cmd_vel_key("") == "cmd_vel"
    assert cmd_vel_key("tb3_1", key_format="rmw_zenoh", domain=3) == (
        "3/tb3_1/cmd_vel/geometry_msgs::msg::dds_::Twist_/"
        "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a"
    )
    assert cmd_vel_key("tb3_1", stamped=True, key_format="rmw_zenoh").startswith(
        "0/tb3_1/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/RIHS01_5f0fcd4f"
    )


def test_the_stopper_sends_one_zero_when_inputs_go_bad_then_nothing() -> None:
    stopper = CmdVelStopper()
    assert stopper.next(0.2, 0.1, good=True) == (0.2, 0.1)
    assert stopper.next(0.2, 0.1, good=False) == (0.0, 0.0)
    assert stopper.next(0.0, 0.0, good=False) is None
    assert stopper.next(0.0, 0.0, good=False) is None
    assert stopper.next(0.1, 0.0, good=True) == (0.1, 0.0)

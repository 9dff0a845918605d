"""``python -m lab.bench.probe ENDPOINT NAMESPACE``: print each Twist cmd_vel heard, as JSON.

A stand-in for a robot's base in multi-host runs (``tests/live/test_multihost.py``, ``fleet
bench multihost``): run inside a robot's network namespace, it subscribes to
``NAMESPACE/cmd_vel`` through the robot-local Zenoh router (what zenoh-bridge-ros2dds would turn
into ``/NAMESPACE/cmd_vel``) and prints one line ``{"t": wall time, "v": linear.x, "w":
angular.z}`` per message, until SIGINT or SIGTERM.
"""

from __future__ import annotations

import json
import sys
import time
from typing import Any

import zenoh

from fleet.node.loop import StopFlag
from fleet.node.zsession import zenoh_config
from fleet.wire.ros2 import TWIST, TYPESTORE, cmd_vel_key


def main(endpoint: str, namespace: str) -> int:
    stop = StopFlag()

    def on_sample(sample: zenoh.Sample) -> None:
        twist: Any = TYPESTORE.deserialize_cdr(sample.payload.to_bytes(), TWIST)
        line = {"t": time.time(), "v": twist.linear.x, "w": twist.angular.z}
        print(json.dumps(line), flush=True)

    config = zenoh_config(mode="client", connect=[endpoint], multicast_scouting=False)
    with (
        zenoh.open(config) as session,
        session.declare_subscriber(cmd_vel_key(namespace), on_sample),
    ):
        print(json.dumps({"ready": True}), flush=True)
        while not stop.wait(0.5):
            pass
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))

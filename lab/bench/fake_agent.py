"""``python -m lab.bench.fake_agent ENDPOINT FLEET ROBOT HZ``: an agent as its guard sees it
(tests/live/test_guard.py, lab.bench.guard).

It holds the agent's liveliness token and puts a ``Command`` (v = 0.1 m/s, w = 0.2 rad/s,
frame_seq counting up) on ``robots/ROBOT/cmd`` HZ times a second (a 10 kHz flood as well as a
50 Hz agent), until killed. It prints ``ready`` once the token is declared and it has begun.
"""

from __future__ import annotations

import sys
import time

import zenoh

from fleet.node.zsession import zenoh_config
from fleet.wire import keys
from fleet.wire.messages import ENCODING, Command, encode

V, W = 0.1, 0.2


def main(endpoint: str, fleet: str, robot: str, hz: float) -> None:
    config = zenoh_config(mode="peer", connect=[endpoint], multicast_scouting=False)
    period = 1.0 / hz
    with (
        zenoh.open(config) as session,
        session.declare_publisher(keys.cmd(fleet, robot), encoding=zenoh.Encoding(ENCODING)) as pub,
        session.liveliness().declare_token(keys.alive(fleet, robot)),
    ):
        print("ready", flush=True)
        start = time.monotonic()
        k = 0
        while True:
            k += 1
            pub.put(encode(Command(seq=k, stamp=k * period, frame_seq=k, v=V, w=W)))
            delay = start + k * period - time.monotonic()
            if delay > 0.0:
                time.sleep(delay)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4]))

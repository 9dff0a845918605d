"""mocap-bridge over real Zenoh: sim/truth in, mocap/frame out, with a fresh ``sent``."""

from __future__ import annotations

import itertools
import signal
import time
from pathlib import Path

import msgspec
import pytest
import zenoh

from fleet.wire import keys
from fleet.wire.messages import ENCODING, Body, Frame, encode
from fleet.wire.zsession import child_args
from tests.conftest import Recorder, Spawn, Spawned, wait_until

PROBE_SEQ = 1_000_000  # probe frames the tests publish themselves count up from here

SCENARIO = """
name = "bridge-test"
duration = 2.0
rate = 20.0

[control]
d = 1.0

[[robots]]
id = "r1"
pose = [2.0, 0.0, 1.57]
[[robots]]
id = "r2"
pose = [-1.0, 1.7, -0.5]
[[robots]]
id = "r3"
pose = [-1.0, -1.7, 0.5]

[[targets]]
id = "t1"
path = [[0.0, 0.0, 0.0], [2.0, 0.2, 0.1]]
"""


def _frame(seq: int) -> Frame:
    bodies = [
        Body(id="r1", kind="robot", x=1.0, y=2.0, yaw=0.5),
        Body(id="t1", kind="target", x=0, y=0),
    ]
    return Frame(seq=seq, stamp=seq * 0.01, bodies=bodies, sent=time.time())


def _put_truth(bus: zenoh.Session, fleet: str, payload: bytes) -> None:
    bus.put(keys.truth(fleet), payload, encoding=zenoh.Encoding(ENCODING))


def _seqs(recorder: Recorder) -> set[int]:
    return {f.seq for f in recorder.decoded(Frame)}


def _bridge_up(spawn: Spawn, router: str, bus: zenoh.Session, fleet: str, out: Recorder) -> Spawned:
    """Start the bridge; return once a probe frame published on sim/truth came back."""
    bridge = spawn(["-m", "mocap_bridge", "--source", "sim", *child_args(router, fleet)])
    probes = itertools.count(PROBE_SEQ)

    def forwarded() -> bool:
        assert bridge.poll() is None, "the bridge exited"
        _put_truth(bus, fleet, encode(_frame(next(probes))))
        return any(s >= PROBE_SEQ for s in _seqs(out))

    wait_until(forwarded, 10.0, "the bridge to forward a probe frame")
    return bridge


def test_forwards_sim_frames_with_a_fresh_sent(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, tmp_path: Path
) -> None:
    scenario = tmp_path / "bridge.toml"
    scenario.write_text(SCENARIO)
    with (
        Recorder(bus, keys.truth(fleet_name)) as truth,
        Recorder(bus, keys.frame(fleet_name)) as mocap,
    ):
        bridge = _bridge_up(spawn, router, bus, fleet_name, mocap)
        sim = spawn(["-m", "sim", str(scenario), "--speed", "4", *child_args(router, fleet_name)])
        assert sim.wait(20.0) == 0
        wait_until(lambda: 39 in _seqs(mocap), 5.0, "the last sim frame on mocap/frame")
        assert bridge.stop(signal.SIGINT) == 0
        sim_frames = {f.seq: f for f in truth.decoded(Frame) if f.seq < PROBE_SEQ}
        samples = mocap.samples()
    assert {s.encoding for s in samples} == {ENCODING}
    assert f"forwarded {len(samples)} frames" in bridge.output()  # the probes and the sim's
    decoder = msgspec.msgpack.Decoder(Frame)
    decoded = [(s.at, decoder.decode(s.payload)) for s in samples]
    out = [(at, f) for at, f in decoded if f.seq < PROBE_SEQ]
    assert [f.seq for _, f in out] == sorted(sim_frames)  # every one, in order
    for arrived, f in out:
        src = sim_frames[f.seq]
        assert (f.stamp, f.bodies, f.schema) == (src.stamp, src.bodies, src.schema)
        assert src.sent < f.sent <= arrived  # stamped when the bridge published it
        assert f.sent - src.sent < 1.0


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_survives_garbage_on_sim_truth(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, signum: int
) -> None:
    with Recorder(bus, keys.frame(fleet_name)) as mocap:
        bridge = _bridge_up(spawn, router, bus, fleet_name, mocap)
        _put_truth(bus, fleet_name, b"\xc1 garbage")
        nan_body = {"id": "r1", "kind": "robot", "x": float("nan"), "y": 0.0, "valid": True}
        _put_truth(
            bus, fleet_name, msgspec.msgpack.encode({"seq": 5, "stamp": 0.0, "bodies": [nan_body]})
        )
        _put_truth(bus, fleet_name, encode(_frame(7)))
        wait_until(lambda: 7 in _seqs(mocap), 5.0, "the good frame after the garbage")
        assert bridge.poll() is None
        assert bridge.stop(signum) == 0
        assert 5 not in _seqs(mocap)
    last = bridge.output().strip().splitlines()[-1]
    assert "dropped 2 malformed" in last

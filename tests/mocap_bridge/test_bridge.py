"""mocap-bridge over real Zenoh: sim/truth in, mocap/frame out, with a fresh ``sent``."""

from __future__ import annotations

import contextlib
import itertools
import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import cast

import msgspec
import pytest
import zenoh

from fleet.node.zsession import child_args
from fleet.wire import keys
from fleet.wire.messages import ENCODING, Body, Frame, GuardState, encode
from mocap_bridge.process import Forwarder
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


TEAM = ("r1", "r2", "r3")
NOT_OUT = ["(not out yet)"]


def _team_frame(seq: int, stamp: float, invalid: tuple[str, ...] = ()) -> Frame:
    """r1..r3 (r3 first: the active list is in team order) and a target."""
    bodies = [
        Body(
            id=r,
            kind="robot",
            x=float("nan") if r in invalid else 1.0,
            y=0.0,
            valid=r not in invalid,
        )
        for r in ("r3", "r1", "r2")
    ]
    return Frame(seq=seq, stamp=stamp, bodies=[*bodies, Body(id="t1", kind="target", x=0, y=0)])


class _Feed:
    """Frames into the bridge (on sim/truth), one a call, stamps 0.02 s apart; what came out."""

    def __init__(self, bus: zenoh.Session, fleet: str, out: Recorder) -> None:
        self._bus, self._fleet, self._out = bus, fleet, out
        self._seq = itertools.count()
        self.stamp = 0.0

    def put(self, invalid: tuple[str, ...] = (), dt: float = 0.02) -> int:
        seq = next(self._seq)
        self.stamp += dt
        _put_truth(self._bus, self._fleet, encode(_team_frame(seq, self.stamp, invalid)))
        return seq

    def active(self, seq: int) -> list[str] | None:
        """The active list of frame ``seq`` as the bridge published it (``NOT_OUT``: the frame
        has not come out)."""
        return next((f.active for f in self._out.decoded(Frame) if f.seq == seq), NOT_OUT)

    def until(self, expected: list[str], what: str, invalid: tuple[str, ...] = ()) -> None:
        """Feed frames until one comes out with ``expected`` as its active list."""
        sent: list[int] = []

        def done() -> bool:
            sent.append(self.put(invalid))
            return any(self.active(s) == expected for s in sent[-50:])

        wait_until(done, 10.0, what)

    def steady(self, expected: list[str], frames: int, invalid: tuple[str, ...] = ()) -> None:
        """The next ``frames`` frames all come out with ``expected``."""
        seqs = [self.put(invalid) for _ in range(frames)]
        wait_until(lambda: all(self.active(s) is not NOT_OUT for s in seqs), 10.0, "the frames")
        assert [self.active(s) for s in seqs] == [expected] * frames


def _state(robot: str, armed: bool) -> bytes:
    return encode(
        GuardState(robot=robot, armed=armed, zero="" if armed else "disarmed", sent=time.time())
    )


def _bridge(spawn: Spawn, router: str, fleet: str, tmp_path: Path, *extra: str) -> Spawned:
    scenario = tmp_path / "bridge.toml"
    scenario.write_text(SCENARIO)
    return spawn(
        [
            "-m",
            "mocap_bridge",
            "--source",
            "sim",
            "--team",
            str(scenario),
            *extra,
            *child_args(router, fleet),
        ]
    )


def test_active_is_the_robots_with_agent_and_guard_alive_armed_and_seen(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, tmp_path: Path
) -> None:
    """Tokens and states as the agents and guards give them: r1's guard was armed before the
    bridge started (it learns it from its query), r2's is armed later, r3's never. Then r2's
    agent goes away, r1 is disarmed, r3 is armed; garbage on a guard key is counted."""
    liveliness = bus.liveliness()
    states = {"r1": _state("r1", True)}

    def answer(query: zenoh.Query) -> None:
        for robot, payload in states.items():
            query.reply(keys.guard(fleet_name, robot), payload)

    with contextlib.ExitStack() as stack:
        enter = stack.enter_context
        tokens: dict[tuple[str, str], contextlib.ExitStack] = {}
        for robot in TEAM:
            for kind, key in (("agent", keys.alive), ("guard", keys.guard)):
                token = enter(contextlib.ExitStack())  # closed by the test, or at the end
                token.enter_context(liveliness.declare_token(key(fleet_name, robot)))
                tokens[(kind, robot)] = token
        enter(bus.declare_queryable(keys.all_guards(fleet_name), answer))
        out = enter(Recorder(bus, keys.frame(fleet_name)))
        bridge = _bridge(spawn, router, fleet_name, tmp_path)
        feed = _Feed(bus, fleet_name, out)
        feed.until(["r1"], "r1 active: its state from the query, before any put")
        bus.put(keys.guard(fleet_name, "r2"), _state("r2", True))
        feed.until(["r1", "r2"], "r2 active once its guard says armed")
        feed.steady(["r1", "r2"], 5)
        tokens[("agent", "r2")].close()
        feed.until(["r1"], "r2 gone with its agent's token")
        bus.put(keys.guard(fleet_name, "r1"), _state("r1", False))
        bus.put(keys.guard(fleet_name, "r3"), _state("r3", True))
        feed.until(["r3"], "r1 disarmed, r3 armed")
        bus.put(keys.guard(fleet_name, "r3"), b"\xc1 garbage")
        bus.put(keys.guard(fleet_name, "r3"), _state("r1", True))  # another robot's state
        tokens[("guard", "r3")].close()
        feed.until([], "r3 gone with its guard's token")
        feed.steady([], 3)
        assert bridge.stop(signal.SIGINT) == 0
    assert "dropped 2 malformed guard states" in bridge.output().strip().splitlines()[-1]


def test_without_guards_the_agents_and_the_bodies_decide(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, tmp_path: Path
) -> None:
    with contextlib.ExitStack() as stack:
        enter = stack.enter_context
        for robot in ("r2", "r3"):
            enter(bus.liveliness().declare_token(keys.alive(fleet_name, robot)))
        out = enter(Recorder(bus, keys.frame(fleet_name)))
        bridge = _bridge(spawn, router, fleet_name, tmp_path, "--no-guards")
        feed = _Feed(bus, fleet_name, out)
        feed.until(["r2", "r3"], "r2 and r3 active without guards")
        feed.steady(["r2", "r3"], 5)
        assert bridge.stop(signal.SIGINT) == 0


def test_an_occluded_robot_stays_for_drop_after_of_frame_time_then_leaves_and_comes_back(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, tmp_path: Path
) -> None:
    with contextlib.ExitStack() as stack:
        enter = stack.enter_context
        for robot in TEAM:
            enter(bus.liveliness().declare_token(keys.alive(fleet_name, robot)))
        out = enter(Recorder(bus, keys.frame(fleet_name)))
        bridge = _bridge(spawn, router, fleet_name, tmp_path, "--no-guards", "--drop-after", "0.5")
        feed = _Feed(bus, fleet_name, out)
        feed.until(list(TEAM), "every robot active")
        # r2 occluded: 0.02 s a frame, in for 0.48 s of frame time (24 frames), then out
        seqs = [feed.put(invalid=("r2",)) for _ in range(40)]
        wait_until(lambda: feed.active(seqs[-1]) is not NOT_OUT, 10.0, "the occluded frames")
        got = [feed.active(s) for s in seqs]
        assert got == [list(TEAM)] * 24 + [["r1", "r3"]] * 16
        feed.steady(list(TEAM), 3)  # seen again: back at once
        assert bridge.stop(signal.SIGINT) == 0


class _Publisher:
    """Stands in for a zenoh.Publisher: keeps what is put."""

    def __init__(self) -> None:
        self.payloads: list[bytes] = []

    def put(self, payload: bytes) -> None:
        self.payloads.append(payload)


@pytest.mark.parametrize("active", [None, lambda frame: ["r1"]], ids=["no team", "team"])
def test_each_forwarded_frame_carries_the_fleet_file_hash(
    active: Callable[[Frame], list[str]] | None,
) -> None:
    pub = _Publisher()
    forward = Forwarder(cast(zenoh.Publisher, pub), active, "0123456789ab")
    forward(_frame(1))
    Forwarder(cast(zenoh.Publisher, pub), active)(_frame(2))  # a bridge without --team
    got = [msgspec.msgpack.decode(p, type=Frame) for p in pub.payloads]
    assert [(f.seq, f.team_hash) for f in got] == [(1, "0123456789ab"), (2, "")]
    assert got[0].active == (None if active is None else ["r1"])

"""A host of several agents (``robot-agent FILE --robot r1 --robot r2 --robot r3``) against the
same agents as separate processes: fed the same frames, frame by frame, both send the same
commands and telemetry (bit for bit, the wall-clock fields aside), on the same keys; and the
host's refusals (``--tls``, a robot twice) are one line and exit 2.

Frames go out one at a time, the next once all six agents answered the last, so every agent
handles every frame (none is skipped for a newer one). Nothing here is timed."""

from __future__ import annotations

import contextlib
from functools import partial
from pathlib import Path

import pytest
import zenoh

from fleet.node.zsession import child_args
from fleet.wire import keys
from fleet.wire.messages import ENCODING, Command, Telemetry, encode
from robot_agent.process import cli
from tests.conftest import Recorder, Spawn, wait_until
from tests.robot_agent.helpers import SCENARIO, lockstep_run, make_frame

HOSTED = ("r1", "r2", "r3")
FRAMES = range(300, 340)  # frames of the lockstep run (moving, the PID's state carried on)
START = 60.0  # s, bound on the agents' start-up
WAIT = 30.0  # s, bound on each frame's answers


def _numbers(t: Telemetry) -> tuple[object, ...]:
    """Telemetry without what depends on the wall clock: ``sent``, ``compute_us`` and ``seq``
    (which counts the zeros sent while no frame came yet, as many as the start-up took)."""
    fields = [f for f in t.__struct_fields__ if f not in ("sent", "compute_us", "seq")]
    return tuple(getattr(t, f) for f in fields)


def test_hosted_and_separate_agents_send_the_same_commands_for_the_same_frames(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str
) -> None:
    run = lockstep_run(duration=8.0)
    hosted_fleet, separate_fleet = f"{fleet_name}h", f"{fleet_name}s"
    with contextlib.ExitStack() as stack:
        cmds = {
            (f, r): stack.enter_context(Recorder(bus, keys.cmd(f, r)))
            for f in (hosted_fleet, separate_fleet)
            for r in HOSTED
        }
        tels = {
            (f, r): stack.enter_context(Recorder(bus, keys.telemetry(f, r)))
            for f in (hosted_fleet, separate_fleet)
            for r in HOSTED
        }
        pubs = [
            stack.enter_context(
                bus.declare_publisher(keys.frame(f), encoding=zenoh.Encoding(ENCODING))
            )
            for f in (hosted_fleet, separate_fleet)
        ]
        flags = [flag for r in HOSTED for flag in ("--robot", r)]
        host = spawn(
            ["-m", "robot_agent", str(SCENARIO), *flags, *child_args(router, hosted_fleet)]
        )
        separate = [
            spawn(
                [
                    "-m",
                    "robot_agent",
                    str(SCENARIO),
                    "--robot",
                    r,
                    *child_args(router, separate_fleet),
                ]
            )
            for r in HOSTED
        ]
        alive: set[str] = set()

        def on_alive(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                alive.add(str(sample.key_expr))

        for f in (hosted_fleet, separate_fleet):
            stack.enter_context(
                bus.liveliness().declare_subscriber(keys.all_alive(f), on_alive, history=True)
            )
        tokens = {keys.alive(f, r) for f in (hosted_fleet, separate_fleet) for r in HOSTED}
        wait_until(lambda: alive >= tokens, START, "the six agents' tokens")

        def answered(seq: int) -> bool:
            return all(
                any(c.frame_seq == seq for c in rec.decoded(Command)) for rec in cmds.values()
            )

        for seq, k in enumerate(FRAMES):
            frame = encode(make_frame(run, k, seq=seq))
            for pub in pubs:
                pub.put(frame)
            wait_until(partial(answered, seq), WAIT, f"every agent's command for frame {seq}")

        for r in HOSTED:
            got = {
                f: [c for c in cmds[(f, r)].decoded(Command) if c.frame_seq >= 0]
                for f in (hosted_fleet, separate_fleet)
            }
            assert [c.frame_seq for c in got[hosted_fleet]] == list(range(len(FRAMES)))
            assert [(c.frame_seq, c.stamp, c.v, c.w) for c in got[hosted_fleet]] == [
                (c.frame_seq, c.stamp, c.v, c.w) for c in got[separate_fleet]
            ], r
            reports = {
                f: [_numbers(t) for t in tels[(f, r)].decoded(Telemetry) if t.frame_seq >= 0]
                for f in (hosted_fleet, separate_fleet)
            }
            assert reports[hosted_fleet] == reports[separate_fleet], r
            assert {t[0] for t in reports[hosted_fleet]} == {r}  # its own robot field
        moving = [c.v for c in cmds[(hosted_fleet, "r1")].decoded(Command) if c.frame_seq >= 0]
        assert any(v != 0.0 for v in moving), "the frames drove nobody: nothing was compared"
        assert host.stop() == 0, host.output()
        for child in separate:
            assert child.stop() == 0, child.output()
        for r in HOSTED:  # the host's last words: each robot's own final zero

            def stopped(rec: Recorder = tels[(hosted_fleet, r)]) -> bool:
                return any(t.status == "stopped" for t in rec.decoded(Telemetry))

            wait_until(stopped, WAIT, f"{r}'s final zero")
            last = cmds[(hosted_fleet, r)].decoded(Command)[-1]
            assert (last.v, last.w) == (0.0, 0.0)


@pytest.mark.parametrize(
    ("extra", "said"),
    [
        (["--robot", "r2", "--tls", "keys"], "--tls with several --robot"),
        (["--robot", "r1"], "a robot is given twice"),
        (["--robot", "nobody"], "no robot 'nobody'"),
    ],
)
def test_a_host_refuses_tls_a_robot_twice_or_an_unknown_robot_in_one_line(
    extra: list[str], said: str, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    code = cli([str(SCENARIO), "--robot", "r1", *extra])
    err = capsys.readouterr().err
    assert code == 2, err
    assert said in err
    assert len(err.strip().splitlines()) == 1, err

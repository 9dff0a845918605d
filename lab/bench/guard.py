"""``python -m lab.bench.guard [--robots N] [--trials T]``: how fast the guards zero the bases.

The details are in docs/runtime.md, "`lab/bench/guard.py`".
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from signal import SIGKILL

import msgspec
import zenoh

from fleet.node.zsession import child_args
from fleet.wire import keys
from fleet.wire.messages import ENCODING, Command, encode
from lab.bench.children import Child, Children, local_router, wait_until
from lab.bench.transport import team_scenario
from lab.live.estop import make_estop, send

START = 60.0  # s, bound on a child's start-up


class Bases:
    """Every base command heard, per robot: (arrival wall time, sent, v, w)."""

    def __init__(self, session: zenoh.Session, fleet: str) -> None:
        self._lock = threading.Lock()
        self.heard: dict[str, list[tuple[float, float, float, float]]] = {}
        decoder = msgspec.msgpack.Decoder(Command)

        def on_sample(sample: zenoh.Sample) -> None:
            at = time.time()
            robot = keys.robot_of(str(sample.key_expr))
            c = decoder.decode(sample.payload.to_bytes())
            if robot is not None:
                with self._lock:
                    self.heard.setdefault(robot, []).append((at, c.sent, c.v, c.w))

        self._sub = session.declare_subscriber(keys.all_bases(fleet), on_sample)

    def first_zero(self, robot: str, after: float) -> tuple[float, float] | None:
        """(sent, heard) of the first zero the guard sent after wall time ``after``."""
        with self._lock:
            heard = list(self.heard.get(robot, ()))
        zeros = ((sent, at) for at, sent, v, w in heard if sent >= after and v == w == 0.0)
        return next(zeros, None)

    def driving(self, robot: str, after: float) -> bool:
        with self._lock:
            heard = list(self.heard.get(robot, ()))
        return any(sent >= after and v != 0.0 for _, sent, v, _ in heard)


def _wait_zeros(bases: Bases, robots: Sequence[str], after: float) -> tuple[float, float, float]:
    """Seconds from ``after`` to the last of the robots' first zeros: (sent, heard), and to the
    first robot's (sent): the spread between the two is the guards waiting for a core."""
    wait_until(
        lambda: all(bases.first_zero(r, after) is not None for r in robots), 10.0, "the zeros"
    )
    zeros = [bases.first_zero(r, after) or (after, after) for r in robots]
    last = max(z[0] for z in zeros) - after, max(z[1] for z in zeros) - after
    return (*last, min(z[0] for z in zeros) - after)


def _figures(values_s: Sequence[float]) -> dict[str, float]:
    return {
        "p50": round(statistics.median(values_s) * 1e3, 2),
        "max": round(max(values_s) * 1e3, 2),
    }


def nice_prefix(nice: int | None) -> list[str]:
    """``nice -n N``, to start a guard at niceness N (negative: before the other processes;
    needs root, as a systemd ``Nice=`` would give it), or nothing for None."""
    return [] if nice is None else ["nice", "-n", str(nice)]


def bench_guard(
    robots: int = 5, trials: int = 20, guard_nice: int | None = None
) -> dict[str, object]:
    """Engage and release a fleet-wide e-stop, and kill an agent, ``trials`` times each over
    ``robots`` guards (see the module doc); ``guard_nice``: the guards' niceness."""
    ids = [f"r{k + 1}" for k in range(robots)]
    fleet = f"benchguard{int(time.time())}"
    estops: list[tuple[float, float, float]] = []  # (to the last zero, hearing it, the first)
    kills: list[tuple[float, float, float]] = []
    with (
        tempfile.TemporaryDirectory() as tmp,
        local_router() as (endpoint, session),
        Children() as kids,
    ):
        path = Path(tmp) / "team.toml"
        path.write_text(team_scenario(robots, 60.0))
        bases = Bases(session, fleet)
        flags = child_args(endpoint, fleet)
        for robot in ids:
            kids.start(
                "-m", "robot_guard", str(path), "--robot", robot, *flags,
                prefix=nice_prefix(guard_nice),
            )  # fmt: skip
        agents: dict[str, Child] = {}

        def start_agent(robot: str) -> None:
            agents[robot] = kids.start("-m", "lab.bench.fake_agent", endpoint, fleet, robot, "50")

        for robot in ids:
            start_agent(robot)

        def arm() -> float:
            since = time.time()
            deadline = time.monotonic() + START
            while send(session, fleet, make_estop(False, ids)).unconfirmed():
                if time.monotonic() > deadline:
                    raise TimeoutError("the guards did not confirm the go")
            wait_until(lambda: all(bases.driving(r, since) for r in ids), START, "driving")
            return since

        arm()
        for k in range(trials):
            at = time.time()
            stop = encode(make_estop(True))
            session.put(keys.estop(fleet), stop, encoding=zenoh.Encoding(ENCODING))
            estops.append(_wait_zeros(bases, ids, at))
            arm()
            victim = ids[k % robots]
            at = time.time()
            agents[victim].signal(SIGKILL)
            kills.append(_wait_zeros(bases, [victim], at))
            start_agent(victim)
            since = time.time()
            wait_until(partial(bases.driving, victim, since), START, f"{victim}'s agent back")
    return {
        "robots": robots,
        "trials": trials,
        "guard_nice": guard_nice,
        "estop_to_zero_ms": _figures([e[0] for e in estops]),
        "kill_to_zero_ms": _figures([k[0] for k in kills]),
        "estop_heard_ms": _figures([e[1] for e in estops]),
        "estop_first_zero_ms": _figures([e[2] for e in estops]),
        "kill_heard_ms": _figures([k[1] for k in kills]),
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lab.bench.guard", description=__doc__)
    parser.add_argument("--robots", type=int, default=5, help="guards (and agents) to run")
    parser.add_argument("--trials", type=int, default=20, help="e-stops and kills, each")
    parser.add_argument(
        "--guard-nice",
        type=int,
        metavar="N",
        help="start the guards at niceness N (negative needs root; default: as this process)",
    )
    args = parser.parse_args(argv)
    print(json.dumps(bench_guard(args.robots, args.trials, args.guard_nice)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

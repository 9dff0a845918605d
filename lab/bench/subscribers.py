"""``python -m lab.bench.subscribers``: what one received sample costs a process, by how it
subscribes. The measure behind robot_guard.host.WILDCARD_SHARE.

The details are in docs/runtime.md, "`lab/bench/subscribers.py`".
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence

import zenoh

from fleet.node.zsession import zenoh_config

WAYS = ("per_key", "wildcard", "direct")
START = 30.0  # s the publisher may take to start sending (a fresh clone compiles its imports)


def publish(port: int, n_keys: int, rate: float, lifetime: float) -> None:
    """The publisher: listens on ``port`` and puts ``n_keys`` samples every 1 / ``rate`` s
    until it is interrupted, or for ``lifetime`` s at most."""
    config = zenoh_config(mode="peer", listen=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False)
    with zenoh.open(config) as session:
        pubs = [session.declare_publisher(f"bench/r{k}/cmd") for k in range(n_keys)]
        payload = b"x" * 60
        period = 1.0 / rate
        next_at = time.perf_counter()
        end = next_at + lifetime
        try:
            while next_at < end:
                for pub in pubs:
                    pub.put(payload)
                next_at += period
                time.sleep(max(next_at - time.perf_counter(), 0.0))
        except KeyboardInterrupt:
            pass


def _cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def receive(port: int, n_keys: int, way: str, seconds: float) -> tuple[float, float]:
    """(samples a second, CPU µs per sample) received ``way`` for ``seconds``, after 1 s."""
    config = zenoh_config(mode="peer", connect=[f"tcp/127.0.0.1:{port}"], multicast_scouting=False)
    got = [0]

    def on_sample(sample: zenoh.Sample) -> None:
        sample.payload.to_bytes()
        str(sample.key_expr)
        got[0] += 1

    handler: Callable[[zenoh.Sample], None] | zenoh.handlers.Callback[zenoh.Sample]
    with zenoh.open(config) as session:
        if way == "wildcard":
            subs = [session.declare_subscriber("bench/*/cmd", on_sample)]
        else:
            handler = (
                zenoh.handlers.Callback(on_sample, indirect=False) if way == "direct" else on_sample
            )
            subs = [session.declare_subscriber(f"bench/r{k}/cmd", handler) for k in range(n_keys)]
        deadline = time.monotonic() + START
        while got[0] == 0 and time.monotonic() < deadline:  # the publisher is up
            time.sleep(0.05)
        time.sleep(1.0)  # the routes settle
        count0, cpu0, wall0 = got[0], _cpu(), time.perf_counter()
        time.sleep(seconds)
        count, cpu, wall = got[0] - count0, _cpu() - cpu0, time.perf_counter() - wall0
        del subs  # closing the session undeclares them
    if count == 0:
        raise RuntimeError(f"{way}: no sample came in {seconds:g} s")
    return count / wall, cpu / count * 1e6


def bench_subscribers(n_keys: int, rate: float, seconds: float) -> dict[str, object]:
    from lab.bench.transport import free_port  # not in the publisher: it starts faster

    port = free_port()
    lifetime = START + len(WAYS) * (seconds + 2.0)  # it ends by itself, should the stop not come
    publisher = subprocess.Popen(
        [sys.executable, "-m", "lab.bench.subscribers", "--publish", str(port),
         "--keys", str(n_keys), "--rate", str(rate), "--lifetime", str(lifetime)],
        start_new_session=True,
    )  # fmt: skip
    costs: dict[str, float] = {}
    rates: list[float] = []
    try:
        for way in WAYS:
            per_s, us = receive(port, n_keys, way, seconds)
            costs[way] = round(us, 2)
            rates.append(round(per_s))
    finally:
        os.killpg(publisher.pid, signal.SIGINT)
        try:
            publisher.wait(10.0)
        except subprocess.TimeoutExpired:  # interrupted while it was still starting up
            os.killpg(publisher.pid, signal.SIGKILL)
            publisher.wait(10.0)
    return {
        "keys": n_keys,
        "samples_per_s": rates,
        "cpu_us_per_sample": costs,
        "load_average_1m": round(os.getloadavg()[0], 2),
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lab.bench.subscribers", description=__doc__)
    parser.add_argument("--keys", type=int, default=25, help="keys and subscribers (default 25)")
    parser.add_argument("--rate", type=float, default=200.0, help="puts per key a second (200)")
    parser.add_argument("--seconds", type=float, default=5.0, help="each way's span (default 5)")
    parser.add_argument("--publish", type=int, metavar="PORT", help=argparse.SUPPRESS)
    parser.add_argument("--lifetime", type=float, default=60.0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.keys < 1 or not args.rate > 0.0 or not args.seconds > 0.0:
        parser.error("--keys must be >= 1, --rate and --seconds > 0")
    if args.publish is not None:
        publish(args.publish, args.keys, args.rate, args.lifetime)
        return 0
    print(json.dumps(bench_subscribers(args.keys, args.rate, args.seconds), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

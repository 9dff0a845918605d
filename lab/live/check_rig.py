"""``fleet check-rig RIG``: a guided check of a rig's axes against the live mocap.

The details are in docs/rig-file.md, "`lab/live/check_rig.py`".
"""

from __future__ import annotations

import argparse
import contextlib
import queue
import sys
import time
from collections.abc import Callable, Sequence
from typing import TextIO

from fleet.config.loader import ConfigError
from fleet.config.rig import Rig, RigBody
from fleet.config.rig_check import (
    PROMPTS,
    STEPS,
    MotionDetector,
    Motions,
    Sample,
    Segment,
    judge,
    report,
)
from fleet.node import exits
from fleet.node.argtypes import positive_float
from mocap_bridge import registry
from mocap_bridge.source import RawCallback, RawPose, Source, SourceError

NAME = "check-rig"
TIMEOUT = 60.0  # s each step waits for its motion by default
_POLL = 0.1  # s between checks of the timeout while no sample comes


class CheckError(ValueError):
    """A check that cannot start (rig, body, source); ``str()`` is one line."""


def pick_body(rig: Rig, name: str | None) -> int:
    """The index of the rig body named ``name`` (its mocap name or its fleet id), or of the
    rig's first robot (its first body) when ``name`` is None."""
    if not rig.bodies:
        raise CheckError(f"rig {rig.name!r} has no bodies")
    if name is None:
        robots = [k for k, b in enumerate(rig.bodies) if b.kind == "robot"]
        return robots[0] if robots else 0
    for k, b in enumerate(rig.bodies):
        if name in (b.name, b.id):
            return k
    known = ", ".join(f"{b.name} ({b.id})" for b in rig.bodies)
    raise CheckError(f"rig {rig.name!r} has no body {name!r}; it has {known}")


def open_source(rig: Rig, raw: RawCallback, log: Callable[[str], None]) -> Source:
    """The rig's ``[source]`` as the bridge builds it (its vendor in
    :mod:`mocap_bridge.registry`), with ``raw`` taking its poses."""
    if rig.source is None:
        raise CheckError(
            f"rig {rig.name!r} has no [source]: check-rig reads the mocap through it "
            "(docs/rig-file.md)"
        )
    return registry.open_rig_source(rig, raw, log)


class _Feed:
    """The chosen body's samples from the source's thread, in a bounded queue (a full queue
    drops the newest: the check reads far faster than a mocap streams)."""

    def __init__(self, index: int) -> None:
        self.index = index
        self.samples: queue.Queue[Sample] = queue.Queue(maxsize=100_000)
        self.frames = 0

    def __call__(self, stamp: float, poses: Sequence[RawPose | None]) -> None:
        self.frames += 1
        pose = poses[self.index]
        if pose is not None:
            with contextlib.suppress(queue.Full):
                self.samples.put_nowait(Sample(stamp, pose.position, pose.forward))

    def drain(self, keep: float) -> list[Sample]:
        """Empty the queue; the samples of its last ``keep`` s (so that a body at rest when the
        operator pressed Enter is at rest already)."""
        got: list[Sample] = []
        while True:
            try:
                got.append(self.samples.get_nowait())
            except queue.Empty:
                break
        return [s for s in got if s.t >= got[-1].t - keep] if got else []


def wait_motion(feed: _Feed, detector: MotionDetector, timeout: float) -> Segment | str:
    """The next motion of the body, or why there was none within ``timeout`` s."""
    end = time.monotonic() + timeout
    seen = 0
    while (left := end - time.monotonic()) > 0:
        try:
            sample = feed.samples.get(timeout=min(left, _POLL))
        except queue.Empty:
            continue
        seen += 1
        segment = detector.feed(sample)
        if segment is not None:
            return segment
    if feed.frames == 0:
        return f"no frame from the mocap in {timeout:g} s"
    if seen == 0:
        return f"the body is not tracked (no valid pose in {timeout:g} s)"
    return f"no complete motion in {timeout:g} s (the body was {detector.state})"


def check(
    rig: Rig,
    body: RigBody,
    feed: _Feed,
    *,
    prompt: Callable[[str], None] | None,
    timeout: float,
    settle: float,
    out: TextIO,
) -> int:
    """Run the three steps on a started source's feed; print the report; the exit status."""
    segments: list[Segment] = []
    for k, step in enumerate(STEPS):
        ask = f"step {k + 1}/3: {PROMPTS[step]}"
        detector = MotionDetector(scale=rig.scale, settle=settle)
        if prompt is not None:
            prompt(f"{ask}; press Enter to start ")
            for sample in feed.drain(keep=settle):  # before Enter: only the rest counts
                detector.feed(sample)
        else:
            print(f"{ask} (waiting up to {timeout:g} s)", file=out, flush=True)
        got = wait_motion(feed, detector, timeout)
        if isinstance(got, str):
            print(f"step {k + 1} {step}: {got}", file=out)
            print(f"fix: step {step} saw no motion of body {body.name!r}: {got}", file=out)
            return exits.FAILURE
        segments.append(got)
    verdict = judge(rig, Motions(*segments))
    for line in report(rig, verdict):
        print(line, file=out)
    return exits.OK if verdict.ok else exits.FAILURE


def main(
    rig_path: str,
    body_name: str | None = None,
    *,
    no_prompt: bool = False,
    timeout: float = TIMEOUT,
    settle: float = 0.5,
    out: TextIO | None = None,
    err: TextIO | None = None,
) -> int:
    """``fleet check-rig``: load the rig, open its source, run the check; the report on
    ``out`` (stdout), the source's log and the errors on ``err`` (stderr)."""
    out = sys.stdout if out is None else out
    err = sys.stderr if err is None else err
    try:
        rig = registry.load_rig(rig_path)
        index = pick_body(rig, body_name)
        feed = _Feed(index)
        source = open_source(rig, feed, lambda line: print(f"[{NAME}] {line}", file=err))
    except (ConfigError, CheckError, SourceError) as error:
        print(f"fleet {NAME}: {error}", file=err)
        return exits.USAGE
    body = rig.bodies[index]
    t = rig.transform
    print(
        f"check-rig: rig {rig.name!r}, body {body.name!r} ({body.id}), "
        f"x_axis {t.x_axis!r}, y_axis {t.y_axis!r}, up_axis {t.up_axis!r}, "
        f"yaw_offset {t.yaw_offset:g}" + (" (allow_mirror)" if t.allow_mirror else ""),
        file=out,
        flush=True,
    )

    def ask(text: str) -> None:
        print(text, end="", file=out, flush=True)
        sys.stdin.readline()

    with source:
        source.start(lambda frame: None)
        try:
            return check(
                rig,
                body,
                feed,
                prompt=None if no_prompt else ask,
                timeout=timeout,
                settle=settle,
                out=out,
            )
        except KeyboardInterrupt:
            print(f"fleet {NAME}: interrupted", file=err)
            return exits.INTERRUPTED


HELP = "check a rig's axes against the live mocap: push +x, push +y, turn ccw"
"""Its line in ``fleet --help`` (lab.cli spells it too; tests/test_core_cli.py)."""


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``fleet check-rig``'s arguments, on the ``fleet`` command's subparsers."""
    add_args(sub.add_parser(NAME, help=HELP))


def add_args(p: argparse.ArgumentParser) -> None:
    """``fleet check-rig``'s description and flags, on ``p``."""
    p.description = (
        "Stream one body from the rig's [source] (no bridge, no Zenoh) and guide "
        "three motions: push the body along the lab's +x, then +y (0.3 m or more each), then "
        "turn it counter-clockwise (45 deg or more). Reports each axis sign, the handedness, "
        "the heading sign and where the body stands; exit 0 when the rig agrees, 1 with the "
        "one line of what to fix. See docs/rig-file.md."
    )
    p.add_argument("rig", metavar="RIG", help="the rig file (TOML) with a [source]")
    p.add_argument(
        "--body",
        metavar="NAME",
        help="the body to move: its mocap name or its fleet id (default: the rig's first robot)",
    )
    p.add_argument(
        "--no-prompt",
        action="store_true",
        help="do not wait for Enter before each step: wait for each motion straight away",
    )
    p.add_argument(
        "--timeout",
        type=positive_float,
        default=TIMEOUT,
        metavar="S",
        help=f"s each step waits for its motion (default {TIMEOUT:g})",
    )
    p.add_argument(
        "--settle",
        type=positive_float,
        default=0.5,
        metavar="S",
        help="s the body must rest before and after each motion (default 0.5)",
    )
    p.set_defaults(func=cmd_check_rig)


def cmd_check_rig(args: argparse.Namespace) -> int:
    return main(
        args.rig, args.body, no_prompt=args.no_prompt, timeout=args.timeout, settle=args.settle
    )

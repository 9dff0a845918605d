"""What comes in to one guard, handled in Zenoh's callback threads so that a stop reaches the base
without waiting for the clock loop: its agent's commands and liveliness token, the operator's
e-stops, the router's e-stop latch (the deadman's link, ``--link-timeout``), the frames' heads
(commands ahead of them are refused), and the queries of its state. Each handler decodes its
sample (a malformed one is dropped and counted) and runs one event of the :class:`Node`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TypeVar

import zenoh

from fleet.wire.messages import ENCODING, Command, EStop, FrameHead, Inbox, Latch, encode
from robot_guard.guard import Guard, ToBase
from robot_guard.node import Node

log = logging.getLogger(__name__)
T = TypeVar("T", EStop, FrameHead, Latch)


def _put(inbox: Inbox[T], sample: zenoh.Sample) -> T | None:
    """The message a PUT ``sample`` carries, or None (a DELETE, or malformed: counted)."""
    if sample.kind != zenoh.SampleKind.PUT:
        return None
    return inbox.decode(str(sample.key_expr), sample.payload.to_bytes())


class Inputs:
    """The Zenoh handlers of one guard ``node``, whose state goes out on ``state_key``."""

    def __init__(self, node: Node, state_key: str) -> None:
        self.node = node
        self.robot = node.guard.robot
        self.state_key = state_key
        self.commands: Inbox[Command] = Inbox(Command, log=log.warning)
        self.estops: Inbox[EStop] = Inbox(EStop, log=log.warning)
        self.latches: Inbox[Latch] = Inbox(Latch, log=log.warning)
        self.frames: Inbox[FrameHead] = Inbox(FrameHead, log=log.warning)
        self._encoding = zenoh.Encoding(ENCODING)

    @property
    def dropped(self) -> int:
        """Malformed samples dropped: commands, e-stops, latches and frames."""
        return (
            self.commands.dropped + self.estops.dropped + self.latches.dropped + self.frames.dropped
        )

    def on_cmd(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        guard = self.node.guard
        self.node.handle(lambda now: guard.on_command(self.commands.decode(key, payload), now))

    def on_alive(self, sample: zenoh.Sample) -> None:
        alive = sample.kind == zenoh.SampleKind.PUT
        log.info(f"{self.robot}: agent {'up' if alive else 'gone'}")
        guard = self.node.guard
        self.node.handle(lambda now: guard.on_agent(alive, now))

    def on_estop(self, sample: zenoh.Sample) -> None:
        estop = _put(self.estops, sample)
        if estop is not None and self._moves_estop_seq(lambda g, now: g.on_estop(estop, now)):
            word = "e-stop engaged" if estop.engaged else "armed"
            log.info(f"{self.robot}: {word} (seq {estop.seq}): {self.node.guard.why}")

    def on_latch(self, sample: zenoh.Sample) -> None:
        latch = _put(self.latches, sample)
        if latch is not None and self._moves_estop_seq(lambda g, now: g.on_latch(latch, now)):
            g = self.node.guard
            log.info(f"{self.robot}: e-stop engaged from the latch (seq {g.estop_seq}): {g.why}")

    def on_frame(self, sample: zenoh.Sample) -> None:
        head = _put(self.frames, sample)
        if head is not None:
            guard = self.node.guard
            self.node.handle(lambda now: guard.on_frame(head.seq, head.stamp, now))

    def _moves_estop_seq(self, event: Callable[[Guard, float], ToBase | None]) -> bool:
        """Run ``event`` on the guard; whether it applied an e-stop or a go (a new seq)."""
        guard = self.node.guard
        before = guard.estop_seq
        self.node.handle(lambda now: event(guard, now))
        return guard.estop_seq != before

    def on_query(self, query: zenoh.Query) -> None:
        query.reply(self.state_key, encode(self.node.state()), encoding=self._encoding)

"""What an agent knows of its robot's guard: the newest state heard on ``robots/{id}/guard``
(the guard publishes changes, and each second) or in the reply to the one query at start."""

from __future__ import annotations

import logging
import threading

import zenoh

from fleet.wire.messages import GuardState, Inbox

log = logging.getLogger(__name__)


class GuardView:
    """The newest state heard from this robot's guard (thread-safe; None before any).

    ``lock`` is held while a sample is decoded (the host's, around every decode of its
    callbacks); a malformed one is dropped, said on the log."""

    def __init__(self, lock: threading.Lock | None = None) -> None:
        self._lock = threading.Lock()
        self._decode_lock = lock if lock is not None else threading.Lock()
        self._inbox: Inbox[GuardState] = Inbox(GuardState, log=log.warning)
        self._state: GuardState | None = None

    def put(self, state: GuardState) -> None:
        with self._lock:
            if self._state is None or state.sent >= self._state.sent:
                self._state = state

    def on_sample(self, sample: zenoh.Sample) -> None:
        """The subscriber's callback on ``robots/{id}/guard``."""
        if sample.kind != zenoh.SampleKind.PUT:
            return
        with self._decode_lock:
            state = self._inbox.decode(str(sample.key_expr), sample.payload.to_bytes())
        if state is not None:
            self.put(state)

    def on_reply(self, reply: zenoh.Reply) -> None:
        """The reply handler of the query at start: each good reply as a sample."""
        if reply.ok is not None:
            self.on_sample(reply.ok)

    def held(self) -> str | None:
        """Why the guard holds the robot stopped (not armed), or None when it may drive."""
        with self._lock:
            state = self._state
        if state is None or state.armed:
            return None
        return f"guard: {state.zero or 'disarmed'} ({state.why})"

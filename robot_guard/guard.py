"""The guard's rules, pure: agent commands, its liveliness, e-stops, the e-stop latch, frames
and ticks in; what the base gets out. No Zenoh, no clock of its own (every call takes ``now``,
monotonic seconds).

The details are in docs/reliability.md, "The guard's rules".
"""

from __future__ import annotations

import math
from typing import NamedTuple

from fleet.wire.messages import Command, EStop, GuardState, Latch, ZeroReason

DEFAULT_TIMEOUT = 0.25  # s without an agent command before the base gets zero
DEFAULT_LINK_TIMEOUT = 0.5  # s without the e-stop latch before an armed guard disarms
RELINK = 0.2  # s of latch heard again before the link counts as back
FRAME_ALLOWANCE = 1.0  # s: how far a command's frame may run ahead of the newest frame heard
HEARTBEAT_PERIODS = 2
"""Periods (``1 / rate``) without an output before the guard repeats it: one missed period."""
STARTED = "guard started"


class ToBase(NamedTuple):
    """One command for the base."""

    v: float  # m/s
    w: float  # rad/s
    frame_seq: int  # the agent command's frame, or -1
    stamp: float  # s, the frame stamp of the agent command it answers (the last seen, if none)
    zero: ZeroReason  # why it is zero; "" when it is the agent's command


class Guard:
    """The guard of robot ``robot``: feed it events, send what it returns to the base.

    ``rate`` (Hz) is the agent's command rate: half the highest output rate, and
    :data:`HEARTBEAT_PERIODS` times the heartbeat's (see the module doc); ``timeout`` (s) how
    long the agent's last command stays good. Every method returns the output to send now, or
    None; :meth:`wake_at` says when :meth:`tick` must be called next.
    """

    def __init__(
        self,
        robot: str,
        *,
        rate: float,
        timeout: float = DEFAULT_TIMEOUT,
        start: float = 0.0,
        team_hash: str = "",
        v_max: float = math.inf,
        w_max: float = math.inf,
        link_timeout: float | None = None,
        frame_allowance: int | None = None,
        stamp_allowance: float = math.inf,
    ) -> None:
        if not (math.isfinite(rate) and rate > 0.0):
            raise ValueError(f"Guard: rate must be finite and > 0, got {rate}")
        if not (math.isfinite(timeout) and timeout > 0.0):
            raise ValueError(f"Guard: timeout must be finite and > 0, got {timeout}")
        if not (v_max > 0.0 and w_max > 0.0):
            raise ValueError(f"Guard: v_max and w_max must be > 0, got {v_max}, {w_max}")
        if link_timeout is not None and not (math.isfinite(link_timeout) and link_timeout > 0):
            raise ValueError(f"Guard: link_timeout must be finite and > 0, got {link_timeout}")
        self.robot = robot
        self.team_hash = team_hash  # of its fleet file (fleet.config.digest), in every state
        self.period = 1.0 / rate  # s between two of the agent's commands
        self.gap = self.period / 2.0  # s, the least time between two outputs
        self.heartbeat = HEARTBEAT_PERIODS * self.period  # s without an output before a repeat
        self.timeout = timeout
        self.armed = False
        self.estopped = False
        self.why = STARTED
        self.estop_seq = -1
        self.agent_alive = False
        self._cmd: Command | None = None  # the agent command that drives, if any
        self._cmd_at = start
        self._malformed = False
        self._stamp = 0.0
        self._last: ToBase = ToBase(0.0, 0.0, -1, 0.0, "disarmed")
        self._last_at = -math.inf  # no output yet: the first goes at once
        self._pending: ToBase | None = None
        self.forwarded = 0
        self.repeats = 0  # heartbeats, driving or zero (a zero one counts in zeros too)
        self.zeros = 0
        self.dropped = 0
        self.excess = 0
        self.ignored_estops = 0  # e-stops not newer than the last applied one
        # The last line: the robot's limits, and how far ahead of the frames a command may be.
        self.v_max, self.w_max = v_max, w_max
        self.clamped = 0
        self.frame_allowance = frame_allowance
        self.stamp_allowance = stamp_allowance
        self.refused = 0
        self.newest_frame = -1  # seq of the newest frame heard (-1: none yet)
        self.newest_stamp = -math.inf
        # The deadman: the latch heard (link), when last, and since when without a gap.
        self.link_timeout = link_timeout
        self.link = link_timeout is None
        self._link_at = start
        self._relink_since: float | None = None
        self._rearm_seq: int | None = None  # the go it was armed under when the link went
        self.links_lost = 0

    # -- inputs -------------------------------------------------------------------------------

    def on_command(self, cmd: Command | None, now: float) -> ToBase | None:
        """An agent command; None for one that did not decode or was not finite."""
        lost = self._check_link(now)
        if cmd is not None and self._ahead(cmd):
            self.refused += 1
            return self._offer(self._current(now), now, urgent=True) if lost else None
        if cmd is not None:
            cmd = self._clamp(cmd)
        if cmd is None:
            self.dropped += 1
            self._cmd = None
            self._malformed = True
            return self._offer(self._current(now), now)
        self._stamp = cmd.stamp
        self._malformed = False
        if self._blocked() is None:
            self._cmd, self._cmd_at = cmd, now
            out = self._current(now)
        else:  # answered by a zero that names its frame
            out = self._current(now)._replace(frame_seq=cmd.frame_seq, stamp=cmd.stamp)
        return self._offer(out, now, fresh=True)

    def on_agent(self, alive: bool, now: float) -> ToBase | None:
        """The agent's liveliness token appeared (``alive``) or went away."""
        lost = self._check_link(now)
        if alive == self.agent_alive:
            return self._offer(self._current(now), now, urgent=True) if lost else None
        self.agent_alive = alive
        self._cmd = None  # a command from before the change never drives again
        self._cmd_at = now
        return self._offer(self._current(now), now, urgent=True)

    def on_estop(self, estop: EStop, now: float) -> ToBase | None:
        """An e-stop or a release: applied if it names this robot and is newer."""
        lost = self._check_link(now)
        if (estop.robots and self.robot not in estop.robots) or estop.seq <= self.estop_seq:
            if estop.seq <= self.estop_seq:
                self.ignored_estops += 1
            return self._offer(self._current(now), now, urgent=True) if lost else None
        self._apply(estop, now)
        return self._offer(self._current(now), now, urgent=True)

    def on_latch(self, latch: Latch, now: float) -> ToBase | None:
        """The latch holder's heartbeat: the deadman's, and the stop this robot is held to."""
        before = self.status()
        self._check_link(now)
        if self.link_timeout is not None:
            if self._relink_since is None or now - self._link_at > self.link_timeout:
                self._relink_since = now
            # The first latch links at once; after a loss, only heartbeats heard over RELINK s
            # (not a burst that queued up while the guard was frozen).
            if not self.link and (self.links_lost == 0 or now - self._relink_since >= RELINK):
                self.link = True
        self._link_at = now
        mine = latch.for_robot(self.robot)
        if mine is not None and mine.engaged and mine.seq > self.estop_seq:
            self._apply(mine, now)  # a stop this guard missed
        if self.link and self._rearm_seq is not None:
            if mine is not None and not mine.engaged and mine.seq == self._rearm_seq:
                self.armed = True  # the latch still holds the go it was armed under
                self.why = f"link back, armed under go seq {mine.seq}"
                self._cmd = None
                self._cmd_at = now
            elif mine is not None and mine.seq != self._rearm_seq:
                self.why = f"link lost; latch now at seq {mine.seq}: a new fleet go arms it"
            else:
                self.why = "link lost; the latch holds no go for it: a new fleet go arms it"
            self._rearm_seq = None
        if self.status() == before:
            return None
        return self._offer(self._current(now), now, urgent=True)

    def on_frame(self, seq: int, stamp: float, now: float) -> ToBase | None:
        """A mocap frame heard (only its ``seq`` and ``stamp``): the bound on commands."""
        lost = self._check_link(now)
        if seq > self.newest_frame:
            self.newest_frame = seq
        if stamp > self.newest_stamp:
            self.newest_stamp = stamp
        return self._offer(self._current(now), now, urgent=True) if lost else None

    def tick(self, now: float) -> ToBase | None:
        """Time passed: the deadman, a timeout, a waiting command's slot, or a heartbeat."""
        if self._check_link(now):
            return self._offer(self._current(now), now, urgent=True)
        current = self._current(now)
        if current.zero and not self._last.zero:  # the driving command timed out: a stop
            return self._offer(current, now, urgent=True)
        if self._pending is not None and now >= self._last_at + self.gap:
            out, self._pending = self._pending, None
            return self._emit(out, now)
        if now >= self._last_at + self.heartbeat:
            if self._last_at > -math.inf:  # the very first output is no repeat
                self.repeats += 1
            return self._emit(current, now, fresh=False)
        return None

    def on_stop(self, now: float) -> ToBase:
        """The last output of a stopping guard: zero."""
        self._pending = None
        return self._emit(ToBase(0.0, 0.0, -1, self._stamp, "stopping"), now, fresh=False)

    # -- what it holds ------------------------------------------------------------------------

    def wake_at(self) -> float:
        """The monotonic time :meth:`tick` has something to do (at the latest)."""
        due = self._last_at + self.heartbeat
        if self._pending is not None:
            due = min(due, self._last_at + self.gap)
        if self._cmd is not None and self._last.zero == "":
            due = min(due, self._cmd_at + self.timeout)
        if self.link_timeout is not None and self.link:
            due = min(due, self._link_at + self.link_timeout)
        return due

    @property
    def zero(self) -> ZeroReason:
        """Why the base gets zero now (as last sent)."""
        return self._last.zero

    def status(self) -> tuple[bool, str, int, ZeroReason, bool, bool]:
        """What a change of which is published at once: armed, why, estop_seq, zero, agent,
        link."""
        return (self.armed, self.why, self.estop_seq, self._last.zero, self.agent_alive, self.link)

    def state(self, sent: float = 0.0) -> GuardState:
        """What the guard holds, as published on ``robots/{id}/guard`` (``sent``: wall clock)."""
        return GuardState(
            robot=self.robot,
            armed=self.armed,
            why=self.why,
            estop_seq=self.estop_seq,
            zero=self._last.zero,
            agent_alive=self.agent_alive,
            v=self._last.v,
            w=self._last.w,
            forwarded=self.forwarded,
            zeros=self.zeros,
            dropped=self.dropped,
            excess=self.excess,
            sent=sent,
            team_hash=self.team_hash,
            clamped=self.clamped,
            refused=self.refused,
            link=self.link,
        )

    # -- inside -------------------------------------------------------------------------------

    def _apply(self, estop: EStop, now: float) -> None:
        self.estop_seq = estop.seq
        self.estopped = estop.engaged
        self.armed = not estop.engaged
        self._rearm_seq = None  # an applied stop or go is newer than the one it was armed under
        self.why = estop.why or ("e-stop" if estop.engaged else "go")
        self._cmd = None  # after a stop or a go, only a fresh command drives
        self._cmd_at = now

    def _check_link(self, now: float) -> bool:
        """The deadman: True when the latch has just been lost (an armed guard disarms)."""
        if self.link_timeout is None or not self.link or now - self._link_at <= self.link_timeout:
            return False
        self.link = False
        self.links_lost += 1
        self._relink_since = None
        if self.armed:
            self.armed = False
            self._rearm_seq = self.estop_seq
            self.why = f"link lost: no e-stop latch for {self.link_timeout:g} s"
            self._cmd = None
            self._cmd_at = now
        return True

    def _ahead(self, cmd: Command) -> bool:
        """Whether ``cmd`` answers a frame further ahead of the newest heard than allowed."""
        if self.frame_allowance is None or self.newest_frame < 0:
            return False
        return (
            cmd.frame_seq > self.newest_frame + self.frame_allowance
            or cmd.stamp > self.newest_stamp + self.stamp_allowance
        )

    def _clamp(self, cmd: Command) -> Command:
        """``cmd`` scaled into the limits, both speeds by one factor (the same arc)."""
        scale = min(1.0, self.v_max / abs(cmd.v) if cmd.v else 1.0)
        scale = min(scale, self.w_max / abs(cmd.w) if cmd.w else 1.0)
        if scale >= 1.0:
            return cmd
        self.clamped += 1
        v = math.copysign(min(abs(cmd.v) * scale, self.v_max), cmd.v)
        w = math.copysign(min(abs(cmd.w) * scale, self.w_max), cmd.w)
        return Command(
            seq=cmd.seq, stamp=cmd.stamp, frame_seq=cmd.frame_seq, v=v, w=w, sent=cmd.sent
        )

    def _blocked(self) -> ZeroReason | None:
        """The reason that zeroes any command now (e-stop, link, disarmed, no agent), or None."""
        if self.estopped:
            return "estopped"
        if not self.armed:
            return "link" if self._rearm_seq is not None else "disarmed"
        if not self.link:
            return "link"
        if not self.agent_alive:
            return "no_agent"
        return None

    def _current(self, now: float) -> ToBase:
        """What the base should get now, from the state alone (no fresh answer)."""
        reason = self._blocked()
        if reason is None:
            if self._malformed:
                reason = "malformed"
            elif self._cmd is None or now - self._cmd_at >= self.timeout:
                reason = "timeout"
            else:
                c = self._cmd
                return ToBase(c.v, c.w, c.frame_seq, c.stamp, "")
        return ToBase(0.0, 0.0, -1, self._stamp, reason)

    def _offer(
        self, out: ToBase, now: float, *, urgent: bool = False, fresh: bool = False
    ) -> ToBase | None:
        """Send ``out`` now if it may go, else keep it for the slot (newest wins)."""
        stop = out.zero != "" and self._last.zero == ""
        if urgent or stop or now >= self._last_at + self.gap:
            if self._pending is not None and out.frame_seq < 0:
                # The output that was waiting answered a command: this one answers it instead.
                out = out._replace(frame_seq=self._pending.frame_seq, stamp=self._pending.stamp)
            self._pending = None
            return self._emit(out, now, fresh=fresh)
        if self._pending is not None:
            self.excess += 1
        self._pending = out
        return None

    def _emit(self, out: ToBase, now: float, *, fresh: bool = True) -> ToBase:
        self._last, self._last_at = out, now
        if out.zero:
            self.zeros += 1
        elif fresh:
            self.forwarded += 1
        return out

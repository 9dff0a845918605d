"""The active set: which robots of the team are in the formation, frame by frame (pure).

The details are in docs/protocol.md, "`mocap_bridge/active.py`".
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from fleet.wire.messages import Body

DEFAULT_DROP_AFTER = 2.0  # s of frame time a robot's body may be invalid before it leaves


@dataclass
class _Robot:
    """What the active set knows of one robot."""

    agent: bool = False  # its agent's token exists
    guard: bool = False  # its guard's token exists
    armed: bool = False  # its guard's newest state says armed (False: none yet)
    armed_sent: float = -1.0  # the ``sent`` of that state: an older one does not replace it
    seen: bool = False  # its body was valid in some frame
    unseen: float = 0.0  # s of frame time since its body was last valid


class ActiveSet:
    """Token events, guard states and frames in; each frame's active robots, in team order."""

    def __init__(
        self,
        team: Sequence[str] | None = None,
        *,
        drop_after: float = DEFAULT_DROP_AFTER,
        guards: bool = True,
    ) -> None:
        if not drop_after >= 0.0:  # also refuses NaN
            raise ValueError(f"drop_after must be >= 0 s, got {drop_after!r}")
        if team is not None and len(set(team)) != len(team):
            raise ValueError(f"robot ids of the team must be unique, got {list(team)}")
        self.drop_after = drop_after
        self.guards = guards
        self._learn = team is None
        self._team: list[str] = list(team) if team is not None else []
        self._robots: dict[str, _Robot] = {}
        self._last_stamp: float | None = None

    @property
    def team(self) -> list[str]:
        """The robots the active set is chosen from, in team order."""
        return list(self._team)

    def _robot(self, robot: str) -> _Robot:
        return self._robots.setdefault(robot, _Robot())

    def agent_token(self, robot: str, present: bool) -> None:
        """``robot``'s agent token appeared (``present``) or went away."""
        self._robot(robot).agent = present

    def guard_token(self, robot: str, present: bool) -> None:
        """``robot``'s guard token appeared or went away. Gone, its state is forgotten too: a
        guard that restarts comes back disarmed, and is armed only once it says so."""
        r = self._robot(robot)
        r.guard = present
        if not present:
            r.armed, r.armed_sent = False, -1.0

    def guard_state(self, robot: str, armed: bool, sent: float) -> None:
        """``robot``'s guard says it is ``armed`` (or not), in a state published at ``sent``
        (the guard's wall clock); a state older than the one held is ignored, so a query's
        late answer does not undo a newer change."""
        r = self._robot(robot)
        if sent >= r.armed_sent:
            r.armed, r.armed_sent = armed, sent

    def frame(self, bodies: Iterable[Body], stamp: float) -> list[str]:
        """Take one frame's bodies at ``stamp`` (s, frame time); the active robots."""
        step = 0.0 if self._last_stamp is None else max(stamp - self._last_stamp, 0.0)
        self._last_stamp = stamp
        valid: dict[str, bool] = {}
        for body in bodies:
            if body.kind == "robot" and body.id not in valid:  # the first body with the id
                valid[body.id] = body.valid
                if self._learn and body.id not in self._team:
                    self._team.append(body.id)
        active = []
        for robot in self._team:
            r = self._robot(robot)
            if valid.get(robot, False):
                r.seen, r.unseen = True, 0.0
                tracked = True
            else:
                r.unseen += step
                tracked = r.seen and r.unseen < self.drop_after
            guarded = not self.guards or (r.guard and r.armed)
            if tracked and r.agent and guarded:
                active.append(robot)
        return active

"""The safety filter: the command nearest the controller's that keeps every contact away.

The details are in docs/safety.md, "The filter in the code".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

from fleet.control.formation import Mask, Rows
from fleet.control.occlusion import Ghost
from fleet.control.params import SafetyParams
from fleet.control.qp import HalfPlane, least_violation, nearest_feasible

_ROUNDING = 1e-6  # m, kept on top of a bound that prunes without the exact distance
# When the constraints conflict, each one may be violated by its weight times one slack (a
# speed): a robot pair gives way first (the other robot's filter takes its half too), the
# bodies that do not filter (targets, obstacles, walls, occluded robots) ten times less.
PAIR_WEIGHT = 1.0
BODY_WEIGHT = 0.1
_ACTUATOR = 4  # the first half-planes: the actuator limits, never relaxed
_BINDS = 1e-3  # relative slack within which a command is on a constraint's line


class Filtered(NamedTuple):
    """The filter's command and what it did."""

    v: float  # m/s
    w: float  # rad/s
    active: bool  # the command differs from the controller's
    infeasible: bool  # no command met every constraint: the least violation was chosen
    slack: float = 0.0  # m/s, the largest violation chosen: max_k (a_k . u - b_k) / |a_k|


def _cut_radius(reach: float, gamma: float, contact: float) -> float:
    """Distance beyond which ``gamma (rho^2 - D^2) >= 2 rho reach``: no command can bind."""
    return (reach + math.sqrt(reach * reach + gamma * gamma * contact * contact)) / gamma


class SafetyFilter:
    """The filter of robot ``index`` of a team whose bodies have ``body_radii`` (m), with its
    own limits ``v_max`` (m/s) and ``w_max`` (rad/s)."""

    def __init__(
        self,
        params: SafetyParams,
        body_radii: Sequence[float],
        index: int,
        v_max: float,
        w_max: float,
    ) -> None:
        if not 0 <= index < len(body_radii):
            raise ValueError(f"SafetyFilter: index must be in [0, {len(body_radii)}), got {index}")
        self.params = params
        self.index = index
        self.v_max, self.w_max = v_max, w_max
        lk = params.lookahead
        own = body_radii[index]
        self._robot_contact = [own + r + params.margin + 2.0 * lk for r in body_radii]
        self._target_base = own + params.margin + lk  # + the target's radius
        self._obstacles = [(ox, oy, own + r + params.margin + lk) for ox, oy, r in params.obstacles]
        self._wall = own + params.margin + lk
        # The fastest the look-ahead point can move: what any constraint's left side can reach.
        self.reach = math.hypot(v_max, lk * w_max)
        g = params.gamma
        widest_robot = max(self._robot_contact)
        self._robot_cut2 = _cut_radius(2.0 * self.reach, g, widest_robot) ** 2
        # A robot's look-ahead point is ``lk`` from its centre, so one whose centre is farther
        # than the cut radius + ``lk`` (+ an allowance for rounding) from this robot's
        # look-ahead point is beyond the cut: it is left out without its cos and sin.
        self._robot_near2 = (math.sqrt(self._robot_cut2) + lk + _ROUNDING) ** 2
        self._target_reach = self.reach + params.target_speed_max
        # The cut radius of a target depends on its radius only: kept for the last one seen.
        self._target_default = self._target_cut(params.target_radius)
        self._own_radius = own
        self._obstacle_cuts = [
            (ox, oy, contact, _cut_radius(self.reach, g, contact) ** 2)
            for ox, oy, contact in self._obstacles
        ]

    @property
    def target_contact(self) -> float:
        """The contact distance (m, look-ahead point to centre) of a target of the default
        radius, margin and look-ahead included."""
        return self._target_base + self.params.target_radius

    def _target_cut(self, radius: float) -> tuple[float, float]:
        """A target's contact distance and squared cut radius, for its body ``radius``."""
        contact = self._target_base + radius
        return contact, _cut_radius(self._target_reach, self.params.gamma, contact) ** 2

    def constraints(
        self,
        robots: Rows,
        targets: Rows,
        present: Mask | None = None,
        ghosts: Sequence[Ghost] = (),
        target_speeds: Sequence[float] | None = None,
    ) -> list[HalfPlane]:
        """The half-planes ``a . u <= b`` on this robot's look-ahead velocity, for one frame:
        the four actuator limits first, then the robot pairs, then the other bodies.
        ``target_speeds`` (m/s, one per target row) bound each target's speed; None:
        ``target_speed_max`` for every one."""
        th = robots[self.index][2]
        c, s = math.cos(th), math.sin(th)
        return self._half_planes(
            robots, targets, present, c, s, ghosts, target_speeds=target_speeds
        )[0]

    def _half_planes(
        self,
        robots: Rows,
        targets: Rows,
        present: Mask | None,
        c: float,
        s: float,
        ghosts: Sequence[Ghost] = (),
        *,
        target_speeds: Sequence[float] | None = None,
    ) -> tuple[list[HalfPlane], int]:
        """:meth:`constraints`, with ``(c, s)`` the cos and sin of this robot's heading, and
        where the robot pairs' half-planes end in the list (they start after the actuators').

        Every neighbour costs a squared distance against a squared cut radius computed
        beforehand; only those within it cost more. Long because it runs on every filtered
        step, once per body: one loop per kind of body, inline, no call per neighbour."""
        p = self.params
        g, lk = p.gamma, p.lookahead
        index = self.index
        own = robots[index]
        px, py = own[0] + lk * c, own[1] + lk * s
        out: list[HalfPlane] = [
            (c, s, self.v_max),
            (-c, -s, self.v_max),
            (-s, c, lk * self.w_max),
            (s, -c, lk * self.w_max),
        ]
        cut2, near2 = self._robot_cut2, self._robot_near2
        contacts = self._robot_contact
        cos, sin = math.cos, math.sin
        for j, row in enumerate(robots):
            if present is not None and not present[j]:
                continue  # an absent robot's row is not read
            x, y = row[0], row[1]
            ex, ey = px - x, py - y
            if ex * ex + ey * ey > near2 or j == index:
                continue
            th = row[2]
            dx, dy = px - (x + lk * cos(th)), py - (y + lk * sin(th))
            rho2 = dx * dx + dy * dy
            if rho2 > cut2:
                continue
            contact = contacts[j]
            # -2 (p_i - p_j) . u_i <= gamma h / 2: this agent's half of the pair.
            out.append((-2.0 * dx, -2.0 * dy, 0.5 * g * (rho2 - contact * contact)))
        pairs_end = len(out)
        vt = vt_max = p.target_speed_max
        default = radius = p.target_radius
        contact, cut2 = self._target_default
        for t, row in enumerate(targets):
            dx, dy = px - row[0], py - row[1]
            rho2 = dx * dx + dy * dy
            r = row[2] if len(row) > 2 else default
            if r != radius:
                radius = r
                contact, cut2 = self._target_cut(r)
            if rho2 > cut2:
                continue
            rho = math.sqrt(rho2)
            if target_speeds is not None:  # its own bound (the cut radius stays vt_max's)
                vt = min(target_speeds[t], vt_max)
            out.append((-2.0 * dx, -2.0 * dy, g * (rho2 - contact * contact) - 2.0 * rho * vt))
        for ghost in ghosts:
            if ghost.robot == index:
                continue
            dx, dy = px - ghost.x, py - ghost.y
            rho2 = dx * dx + dy * dy
            contact = self._own_radius + ghost.radius + p.margin + lk
            # Beyond the cut of a contact closing in at reach + growth, nothing can bind
            # (rho >= contact there, so 2 rho growth >= 2 D growth).
            if rho2 > _cut_radius(self.reach + ghost.growth, g, contact) ** 2:
                continue
            bound = g * (rho2 - contact * contact) - 2.0 * contact * ghost.growth
            out.append((-2.0 * dx, -2.0 * dy, bound))
        for ox, oy, contact, cut2 in self._obstacle_cuts:
            dx, dy = px - ox, py - oy
            rho2 = dx * dx + dy * dy
            if rho2 > cut2:
                continue
            out.append((-2.0 * dx, -2.0 * dy, g * (rho2 - contact * contact)))
        if p.arena is not None:
            x_min, x_max, y_min, y_max = p.arena
            w = self._wall
            for ax, ay, room in (
                (1.0, 0.0, x_max - w - px),
                (-1.0, 0.0, px - (x_min + w)),
                (0.0, 1.0, y_max - w - py),
                (0.0, -1.0, py - (y_min + w)),
            ):
                if g * room < self.reach:  # otherwise no command can reach the wall's bound
                    out.append((ax, ay, g * room))
        return out, pairs_end

    def binds(
        self,
        v: float,
        w: float,
        robots: Rows,
        targets: Rows,
        present: Mask | None = None,
        ghosts: Sequence[Ghost] = (),
        *,
        target_speeds: Sequence[float] | None = None,
    ) -> bool:
        """Whether the command ``(v, w)`` lies on (or beyond) the line of some contact's
        half-plane of this frame (a robot, a target, a ghost, an obstacle or a wall; not the
        actuator limits), within a small tolerance. Only the stand-off rule
        (:mod:`fleet.control.standoff`) asks, and only while the robot is stalled."""
        lk = self.params.lookahead
        th = robots[self.index][2]
        c, s = math.cos(th), math.sin(th)
        ux, uy = c * v - lk * s * w, s * v + lk * c * w
        planes, _ = self._half_planes(
            robots, targets, present, c, s, ghosts, target_speeds=target_speeds
        )
        # The first four are the actuator limits (see _half_planes).
        return any(
            ax * ux + ay * uy >= b - _BINDS * (1.0 + abs(b)) for ax, ay, b in planes[_ACTUATOR:]
        )

    def bound(
        self,
        v: float,
        w: float,
        robots: Rows,
        targets: Rows,
        present: Mask | None = None,
        ghosts: Sequence[Ghost] = (),
        *,
        target_speeds: Sequence[float] | None = None,
    ) -> tuple[list[int], list[int]]:
        """The robots and the targets (their indices) whose half-plane the command ``(v, w)``
        lies on (or beyond), within :meth:`binds`'s tolerance. Only the stand-off rule asks
        (:func:`fleet.control.standoff.yields_to`, :func:`~fleet.control.standoff.in_notch`),
        and only while the robot is stalled."""
        lk = self.params.lookahead
        th = robots[self.index][2]
        c, s = math.cos(th), math.sin(th)
        ux, uy = c * v - lk * s * w, s * v + lk * c * w
        px, py = robots[self.index][0] + lk * c, robots[self.index][1] + lk * s
        planes, pairs_end = self._half_planes(
            robots, targets, present, c, s, ghosts, target_speeds=target_speeds
        )
        others, bodies = [], []
        for k in range(_ACTUATOR, len(planes)):
            ax, ay, b = planes[k]
            if ax * ux + ay * uy < b - _BINDS * (1.0 + abs(b)):
                continue
            # A body's normal is 2 (q - p): q is its centre (a robot's: its look-ahead point).
            qx, qy = px + 0.5 * ax, py + 0.5 * ay
            if k < pairs_end:
                others.append(
                    min(
                        (j for j in range(len(robots)) if j != self.index),
                        key=lambda j: (
                            (robots[j][0] + lk * math.cos(robots[j][2]) - qx) ** 2
                            + (robots[j][1] + lk * math.sin(robots[j][2]) - qy) ** 2
                        ),
                    )
                )
            else:
                for t, row in enumerate(targets):
                    if abs(row[0] - qx) + abs(row[1] - qy) < 1e-9 * (1.0 + abs(qx) + abs(qy)):
                        bodies.append(t)
                        break
        return others, bodies

    def __call__(
        self,
        v: float,
        w: float,
        robots: Rows,
        targets: Rows,
        present: Mask | None = None,
        ghosts: Sequence[Ghost] = (),
        *,
        target_speeds: Sequence[float] | None = None,
    ) -> Filtered:
        """The command nearest ``(v, w)`` (in look-ahead velocity) that meets every constraint;
        when none does, the one that violates them least (weighted), then nearest ``(v, w)``."""
        th = robots[self.index][2]
        c, s = math.cos(th), math.sin(th)
        lk = self.params.lookahead
        u0 = (c * v - lk * s * w, s * v + lk * c * w)
        planes, pairs_end = self._half_planes(
            robots, targets, present, c, s, ghosts, target_speeds=target_speeds
        )
        u = nearest_feasible(u0, planes)
        if u is u0:
            return Filtered(v, w, False, False)
        slack, infeasible = 0.0, u is None
        if u is None:
            soft = planes[_ACTUATOR:]
            weights = [PAIR_WEIGHT] * (pairs_end - _ACTUATOR)
            weights += [BODY_WEIGHT] * (len(planes) - pairs_end)
            relaxed = least_violation(u0, planes[:_ACTUATOR], soft, weights)
            if relaxed is None:  # the actuator box is never empty: kept as a last resort
                return Filtered(0.0, w, True, True)
            u = relaxed[0]
            for ax, ay, b in soft:
                norm = math.hypot(ax, ay)
                if norm > 0.0:
                    slack = max(slack, (ax * u[0] + ay * u[1] - b) / norm)
        fv = c * u[0] + s * u[1]
        fw = (-s * u[0] + c * u[1]) / lk
        fv = min(max(fv, -self.v_max), self.v_max)
        fw = min(max(fw, -self.w_max), self.w_max)
        return Filtered(fv, fw, True, infeasible, slack)

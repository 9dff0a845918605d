"""The safety filter's quadratic program, solved exactly: the point nearest ``u0`` in a polygon.

Each agent's filter minimises ``||u - u0||^2`` over the velocity ``u`` of its look-ahead point
(2 variables) subject to a handful of half-planes ``a . u <= b``. For two variables the optimum
is found exactly by enumeration, in plain Python (no compiled solver on a robot's computer):

- if ``u0`` is feasible it is the optimum;
- otherwise the optimum lies on the boundary of at least one constraint that ``u0`` violates
  (``u0 - u*`` is a non-negative combination of the active normals, so some active constraint
  has ``a . u0 > b``); it is either the projection of ``u0`` on that constraint's line, or the
  corner of that line with one other constraint's line. Every such candidate is checked for
  feasibility and the nearest feasible one wins.

With ``m`` constraints of which ``k`` are violated this costs O(k m^2); ``k`` is 1 or 2 in
practice and ``m`` about ten. ``tests/fleet/control/test_qp.py`` checks it against quadprog (a
maintained Goldfarb-Idnani solver) on random instances.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from fleet.control.geometry import Point

HalfPlane = tuple[float, float, float]
"""``(ax, ay, b)``: the constraint ``ax * ux + ay * uy <= b``."""

TOLERANCE = 1e-9
"""Slack allowed on a constraint, relative to its scale, when a candidate is checked."""


_TINY = 1e-150  # a squared normal below this is taken as zero (far below any the filter makes)


def _feasible(ux: float, uy: float, constraints: Sequence[HalfPlane]) -> bool:
    for ax, ay, b in constraints:
        lhs = ax * ux + ay * uy
        # Met without the slack, as most are: the slack (>= 0) is only computed when needed.
        if lhs > b and lhs > b + TOLERANCE * (1.0 + abs(b) + abs(ax) + abs(ay)):
            return False
    return True


def nearest_feasible(u0: Point, constraints: Sequence[HalfPlane]) -> Point | None:
    """``argmin ||u - u0||`` subject to ``a . u <= b`` for every constraint; None if none holds.

    A constraint with a zero normal (or one whose square is below 1e-150) is ``0 <= b``: it is
    met or it makes the problem infeasible. ``u0`` itself is returned (the same tuple) when it
    is feasible.
    """
    x0, y0 = u0
    if _feasible(x0, y0, constraints):
        return u0
    # A normal too small to square safely (two bodies at one point) counts as zero.
    lines: list[HalfPlane] = []
    for h in constraints:
        ax, ay, b = h
        n2 = ax * ax + ay * ay
        if n2 > _TINY:
            lines.append(h)
        elif b < -TOLERANCE * (1.0 + abs(b)):
            return None  # a violated 0 <= b with b < 0: nothing satisfies it
    best: Point | None = None
    best_d2 = math.inf
    for k, (ax, ay, b) in enumerate(lines):
        excess = ax * x0 + ay * y0 - b
        if excess <= 0.0:
            continue  # only a violated constraint can be the first active one
        n2 = ax * ax + ay * ay
        px, py = x0 - excess / n2 * ax, y0 - excess / n2 * ay  # projection on line k
        d2 = (px - x0) ** 2 + (py - y0) ** 2
        if d2 >= best_d2:
            continue  # nothing on line k is nearer than its projection
        if _feasible(px, py, lines):
            best, best_d2 = (px, py), d2
            continue
        for j, (cx, cy, c) in enumerate(lines):
            if j == k:
                continue
            det = ax * cy - ay * cx
            if abs(det) <= 1e-12 * math.sqrt(n2 * (cx * cx + cy * cy)):
                continue  # parallel lines (to rounding): no corner
            qx, qy = (b * cy - ay * c) / det, (ax * c - b * cx) / det
            d2 = (qx - x0) ** 2 + (qy - y0) ** 2
            if d2 < best_d2 and _feasible(qx, qy, lines):
                best, best_d2 = (qx, qy), d2
    return best

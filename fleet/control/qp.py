"""The safety filter's quadratic program, solved exactly: the point nearest ``u0`` in a polygon.

The details are in docs/safety.md, "`fleet/control/qp.py`".
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from fleet.control.geometry import Point

HalfPlane = tuple[float, float, float]
"""``(ax, ay, b)``: the constraint ``ax * ux + ay * uy <= b``."""

TOLERANCE = 1e-9
"""Slack allowed on a constraint, relative to its scale, when a candidate is checked."""


_TINY = 1e-150  # a squared normal at or below it counts as zero (far below any the filter makes)


def _feasible(ux: float, uy: float, constraints: Sequence[HalfPlane]) -> bool:
    for ax, ay, b in constraints:
        lhs = ax * ux + ay * uy
        # Met without the slack, as most are: the slack (>= 0) is only computed when needed.
        if lhs > b and lhs > b + TOLERANCE * (1.0 + abs(b) + abs(ax) + abs(ay)):
            return False
    return True


def _lines(constraints: Sequence[HalfPlane]) -> list[HalfPlane] | None:
    """The constraints with a normal; None if one without is a violated ``0 <= b``.

    A normal too small to square safely (two bodies at one point) counts as zero, and its
    ``0 <= b`` gets the slack of :func:`_feasible`.
    """
    lines: list[HalfPlane] = []
    for h in constraints:
        ax, ay, b = h
        if ax * ax + ay * ay > _TINY:
            lines.append(h)
        elif b < -TOLERANCE * (1.0 + abs(b)):
            return None  # a violated 0 <= b with b < 0: nothing satisfies it
    return lines


def nearest_feasible(u0: Point, constraints: Sequence[HalfPlane]) -> Point | None:
    """``argmin ||u - u0||`` subject to ``a . u <= b`` for every constraint; None if none holds.

    A constraint with a zero normal (or one whose square is at most 1e-150) is ``0 <= b``: it
    is met or it makes the problem infeasible. ``u0`` itself is returned (the same tuple) when
    it is feasible.
    """
    x0, y0 = u0
    if _feasible(x0, y0, constraints):
        return u0
    lines = _lines(constraints)
    if lines is None:
        return None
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


def _violation(ux: float, uy: float, soft: Sequence[HalfPlane]) -> float:
    """``max_k (a_k . u - b_k)``: the largest violation of the (scaled) soft constraints."""
    worst = -math.inf
    for ax, ay, b in soft:
        excess = ax * ux + ay * uy - b
        if excess > worst:
            worst = excess
    return worst


def least_violation(
    u0: Point,
    hard: Sequence[HalfPlane],
    soft: Sequence[HalfPlane],
    weights: Sequence[float],
) -> tuple[Point, float] | None:
    """The command that violates the ``soft`` constraints least, then is nearest ``u0``.

    The relaxed problem has 3 variables, ``u`` and one slack ``sigma``: first the linear
    program ``min sigma`` subject to ``a_k . u <= b_k + w_k |a_k| sigma`` for every soft
    constraint (``w_k`` its weight: the larger, the sooner it gives way; ``sigma`` is then a
    speed when ``u`` is one) and ``a . u <= b`` for every hard one; then ``argmin |u - u0|``
    with ``sigma`` held at that least value (:func:`nearest_feasible`). Returns ``(u, sigma)``,
    ``sigma`` 0 when ``u0``'s problem is feasible, or None when the hard constraints alone
    have no point in common.

    Exact, by enumeration: the hard set is bounded (the filter's is the actuator box), so the
    least ``sigma`` is reached at a vertex of the polytope in ``(u, sigma)``, three of whose
    constraints are active: two hard lines and a soft one (a corner of the hard polygon), one
    hard line and two soft ones, or three soft ones. Every candidate that meets the hard
    constraints is scored by its largest scaled violation; the least wins. With ``m`` soft
    and ``h`` hard constraints that is O((h m^2 + m^3 + h^2) (m + h)), a few hundred products
    for the filter's ``m`` of 1-5, and it runs only on a step whose constraints conflict.
    A soft constraint with a zero normal (two bodies at one point) cannot be helped by any
    ``u``: it bounds ``sigma`` from below by ``-b / w``.

    Long because the enumeration is one piece: the scaling, the candidate vertices of each
    kind and their scores read in the order of the argument above, on local lists.
    """
    if len(weights) != len(soft):
        raise ValueError(f"least_violation: {len(weights)} weights for {len(soft)} constraints")
    both = [*hard, *soft]
    u = nearest_feasible(u0, both)
    if u is not None:
        return u, 0.0
    # Scaled soft rows: g_k(u) = alpha_k . u - beta_k, the violation in units of sigma.
    scaled: list[HalfPlane] = []
    floor = -math.inf
    for (ax, ay, b), w in zip(soft, weights, strict=True):
        if not (math.isfinite(w) and w > 0.0):
            raise ValueError(f"least_violation: weights must be finite and > 0, got {w!r}")
        norm = math.sqrt(ax * ax + ay * ay)
        if norm * norm <= _TINY:
            floor = max(floor, -b / w)
            continue
        k = 1.0 / (w * norm)
        scaled.append((ax * k, ay * k, b * k))
    lines = _lines(hard)
    if lines is None:
        return None  # a hard 0 <= b with b < 0: the hard constraints have no point in common
    candidates: list[Point] = []
    n_h, n_s = len(lines), len(scaled)
    for i in range(n_h):  # corners of the hard polygon
        for j in range(i + 1, n_h):
            corner = _crossing(lines[i], lines[j])
            if corner is not None:
                candidates.append(corner)
    for i in range(n_s):
        ai = scaled[i]
        for j in range(i + 1, n_s):
            aj = scaled[j]
            # g_i = g_j: the line (alpha_i - alpha_j) . u = beta_i - beta_j ...
            tie = (ai[0] - aj[0], ai[1] - aj[1], ai[2] - aj[2])
            for h in lines:  # ... on a hard line
                point = _crossing(tie, h)
                if point is not None:
                    candidates.append(point)
            for k in range(j + 1, n_s):  # ... and g_i = g_k: three soft constraints
                ak = scaled[k]
                point = _crossing(tie, (ai[0] - ak[0], ai[1] - ak[1], ai[2] - ak[2]))
                if point is not None:
                    candidates.append(point)
    best: Point | None = None
    sigma = math.inf
    for point in candidates:
        if _feasible(point[0], point[1], lines):
            score = _violation(point[0], point[1], scaled) if scaled else -math.inf
            if score < sigma:
                best, sigma = point, score
    if best is None:
        return None  # the hard polygon is empty (or has no corner: not the filter's box)
    sigma = max(sigma, floor, 0.0)
    # Nearest u0 among the commands that violate no more than sigma (a hair more, so that a
    # single optimal point is not lost to rounding).
    eps = TOLERANCE * (1.0 + sigma)
    relaxed = [
        (ax, ay, b + w * math.sqrt(ax * ax + ay * ay) * (sigma + eps))
        for (ax, ay, b), w in zip(soft, weights, strict=True)
        if ax * ax + ay * ay > _TINY
    ]
    u = nearest_feasible(u0, [*lines, *relaxed])
    return (best if u is None else u), sigma


def _crossing(first: HalfPlane, second: HalfPlane) -> Point | None:
    """Where the lines ``a . u = b`` of two constraints cross; None if (nearly) parallel."""
    ax, ay, b = first
    cx, cy, c = second
    det = ax * cy - ay * cx
    if abs(det) <= 1e-12 * math.sqrt((ax * ax + ay * ay) * (cx * cx + cy * cy)):
        return None
    return (b * cy - ay * c) / det, (ax * c - b * cx) / det

"""The formation terms of the control law: reference circle, Kabsch rotation, scale, error.

Each function is one equation of the paper (Sec. IV) and can be checked against it.
The reference configuration is a NumPy array of shape (n, 2); the team's current positions come
as Python rows (``Rows``), and one robot's position as a plain (x, y) tuple.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from fleet.control.geometry import Point
from fleet.control.types import FloatArray


def reference_positions(n_robots: int, d0: float) -> FloatArray:
    """q*_i = d0 (cos 2 pi i / n, sin 2 pi i / n), i = 1..n (eq. 4); shape (n, 2)."""
    if n_robots < 1:
        raise ValueError(f"reference_positions: need at least one robot, got {n_robots}")
    if not d0 > 0.0:
        raise ValueError(f"reference_positions: d0 must be > 0, got {d0}")
    angles = 2.0 * np.pi * np.arange(1, n_robots + 1) / n_robots
    positions: FloatArray = d0 * np.column_stack((np.cos(angles), np.sin(angles)))
    return positions


def active_members(active: Mask, slots: Sequence[int] | None = None) -> tuple[int, ...]:
    """The active robots (indices in the robot list), in slot order: ``slots[j]`` ranks robot
    ``j`` (:func:`fleet.control.agent.angular_slots`), the list order without ``slots``."""
    members = [j for j, a in enumerate(active) if a]
    if slots is None:
        return tuple(members)
    if len(slots) != len(active):
        raise ValueError(f"active_members: expected {len(active)} slots, got {len(slots)}")
    return tuple(sorted(members, key=lambda j: slots[j]))


def active_reference(active: Mask, d0: float, slots: Sequence[int] | None = None) -> FloatArray:
    """The reference of the active robots only: eq. 4 with n = k, the number active, shape (k, 2).

    Row r belongs to the r-th active robot in robot-list order; that robot takes the point of
    its rank among the active robots in slot order, so the k robots keep the cyclic order of
    the n-robot formation. Any other cyclic shift of the ranks would only rotate the k-circle by
    a multiple of 2 pi / k, which the Kabsch rotation undoes: every goal is the same. With every
    robot active this is ``reference_positions(n, d0)[slots]``, the reference the step uses.
    k = 2 gives two opposite points, k = 1 the single point (d0, 0).
    """
    ranked = active_members(active, slots)
    k = len(ranked)
    if k == 0:
        raise ValueError("active_reference: no robot is active")
    rank = {j: r for r, j in enumerate(ranked)}
    circle = reference_positions(k, d0)
    return circle[[rank[j] for j in sorted(ranked)]]


def _check_team(name: str, positions: FloatArray, n: int | None = None) -> None:
    if positions.ndim != 2 or positions.shape[1] != 2 or (n is not None and len(positions) != n):
        want = f"({n}, 2)" if n is not None else "(n, 2)"
        raise ValueError(f"{name}: expected shape {want}, got {positions.shape}")


Rows = Sequence[Sequence[float]]  # a team as Python rows (x, y, ...): a list of lists or tuples
Mask = Sequence[bool] | NDArray[np.bool_]  # which robots a frame has


def _check_rows(name: str, positions: Rows, n: int) -> None:
    """Raise unless the team is ``n`` rows of (x, y, ...); only the first row is looked into."""
    try:
        ok = len(positions) == n and (n == 0 or len(positions[0]) >= 2)
    except TypeError:  # a flat list of numbers
        ok = False
    if not ok:
        raise ValueError(f"{name}: expected shape ({n}, 2), got {len(positions)} rows")


class Aligner:
    """The 2-D Kabsch alignment of eqs. 5-8, with the reference part computed once.

    ``C_b`` (the centered reference) is fixed for a team, so each call costs two sums over the
    robots. The sums run in plain Python over rows: for the 3-20 robots of a team that beats
    NumPy's per-call overhead, by far so on a machine whose caches go cold between frames
    (measured in ``fleet bench control`` and docs/control.md).
    """

    def __init__(self, reference: FloatArray) -> None:
        _check_team("Aligner", reference)
        self.reference = np.array(reference, dtype=np.float64)
        c_b = self.reference - self.reference.mean(axis=0)  # eq. 5, C_b = [q*] K_b
        self._c_b: list[tuple[float, float]] = [(float(x), float(y)) for x, y in c_b]
        # Aligners of the same reference give the same angles (fleet.control.shared).
        self.key = self.reference.tobytes()

    def angle(self, positions: Rows) -> float:
        """a_rot = atan2(p_perp, p) (eqs. 7-8) for the team's current positions (n rows x, y).

        p = sum q_b . c_b and p_perp = sum q_b . c_b^perp with Q_b = [q] K_b and
        c^perp = [[0, -1], [1, 0]] c. Because C_b has zero mean, any shift of the q's leaves
        both sums unchanged, so the positions are taken relative to the first robot instead
        of their mean: cheaper, better conditioned far from the origin, and exactly
        p = p_perp = 0 for a team standing at one point, where any R is optimal and 0 is
        returned.
        """
        _check_rows("Aligner.angle", positions, len(self._c_b))
        x0, y0 = positions[0][0], positions[0][1]
        p = p_perp = 0.0
        for q, (cx, cy) in zip(positions, self._c_b, strict=True):
            qx, qy = q[0] - x0, q[1] - y0
            p += qx * cx + qy * cy
            p_perp += qy * cx - qx * cy
        return math.atan2(p_perp, p)

    def angle_of_subset(self, positions: Rows, present: Mask) -> float:
        """a_rot from the robots marked present only (eqs. 5-8 on that sub-team).

        Used when the mocap frame lacks some robots: the alignment of the visible ones, with
        both configurations centered on the visible robots. Every agent that sees the same
        frame gets the same angle. Returns 0 with fewer than two robots present.
        """
        n = len(self._c_b)
        _check_rows("Aligner.angle_of_subset", positions, n)
        if len(present) != n:
            raise ValueError(
                f"Aligner.angle_of_subset: expected present of shape ({n},), got {len(present)}"
            )
        ref = self.reference.tolist()
        picked = [(positions[k], ref[k]) for k in range(n) if present[k]]
        if len(picked) < 2:
            return 0.0
        m = len(picked)
        qx0 = sum(q[0] for q, _ in picked) / m
        qy0 = sum(q[1] for q, _ in picked) / m
        cx0 = sum(c[0] for _, c in picked) / m
        cy0 = sum(c[1] for _, c in picked) / m
        p = p_perp = 0.0
        for q, c in picked:
            qx, qy, cx, cy = q[0] - qx0, q[1] - qy0, c[0] - cx0, c[1] - cy0
            p += qx * cx + qy * cy
            p_perp += qy * cx - qx * cy
        return math.atan2(p_perp, p)


def rotation(a_rot: float) -> tuple[float, float, float, float]:
    """rot_2D(a_rot) as row-major (r11, r12, r21, r22)."""
    c, s = math.cos(a_rot), math.sin(a_rot)
    return (c, -s, s, c)


def rotate(a_rot: float, v: Point) -> Point:
    """R v with R = rot_2D(a_rot)."""
    c, s = math.cos(a_rot), math.sin(a_rot)
    return (c * v[0] - s * v[1], s * v[0] + c * v[1])


def hull_scale(center: Point, g: Point, d: float, reference_norm: float) -> float:
    """s_i = (||q_c - g_i|| + d) / ||q*_c - q*_i|| (eqs. 9-10)."""
    return (math.hypot(center[0] - g[0], center[1] - g[1]) + d) / reference_norm


def center_scale(center_radius: float, reference_norm: float) -> float:
    """The fixed-scale baseline of refs. [1], [18]: s_i = center_radius / ||q*_i||."""
    return center_radius / reference_norm


def configuration_error(center: Point, robot: Point, s: float, rotated_offset: Point) -> Point:
    """u_i = (q_c - q_ri) - s_i R (q*_c - q*_i) (eq. 3): the goal minus the robot's position."""
    return (
        center[0] - robot[0] - s * rotated_offset[0],
        center[1] - robot[1] - s * rotated_offset[1],
    )

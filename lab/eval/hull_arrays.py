"""The target surface for every robot of a frame at once, in NumPy (pure): the metrics' view.

The details are in docs/control.md, "`lab/eval/hull_arrays.py`".
"""

from __future__ import annotations

import numpy as np

from fleet.control.agent import surface_point
from fleet.control.geometry import Point, distance_to_hull
from fleet.control.types import FloatArray


def _edges(hull: list[Point]) -> tuple[FloatArray, FloatArray]:
    """(a, b): each counter-clockwise edge a -> b, the last vertex's first, shape (n, 2) each."""
    b = np.asarray(hull, dtype=np.float64)
    return np.roll(b, 1, axis=0), b


def surface_points(hull: list[Point], center: Point, xy: FloatArray) -> FloatArray:
    """g_i of each robot of ``xy`` (m, 2): where the ray from ``center`` through it leaves the
    hull, along +x for a robot exactly on ``center``; shape (m, 2)."""
    if len(hull) < 3:
        return np.array(
            [surface_point(hull, center, (x, y), (1.0, 0.0)) for x, y in xy.tolist()],
            dtype=np.float64,
        ).reshape(-1, 2)
    ox, oy = center
    dx = xy[:, 0] - ox
    dy = xy[:, 1] - oy
    on_center = (dx == 0.0) & (dy == 0.0)
    dx = np.where(on_center, 1.0, dx)
    dy = np.where(on_center, 0.0, dy)
    a, b = _edges(hull)
    nx = b[:, 1] - a[:, 1]  # outward normal of each edge, as ray_exit computes it
    ny = a[:, 0] - b[:, 0]
    reach = nx * (a[:, 0] - ox) + ny * (a[:, 1] - oy)  # (n,)
    rate = nx[None, :] * dx[:, None] + ny[None, :] * dy[:, None]  # (m, n)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.maximum(reach[None, :] / rate, 0.0)
    t_exit = np.where(rate > 0.0, t, np.inf).min(axis=1)
    finite = np.isfinite(t_exit)
    t_exit = np.where(finite, t_exit, 0.0)
    gx = np.where(finite, ox + t_exit * dx, ox)
    gy = np.where(finite, oy + t_exit * dy, oy)
    return np.stack([gx, gy], axis=1)


def hull_distances(hull: list[Point], xy: FloatArray) -> FloatArray:
    """The distance from each point of ``xy`` (m, 2) to the hull polygon, 0 strictly inside
    it (:func:`~fleet.control.geometry.distance_to_hull`); shape (m,)."""
    if len(hull) < 3:
        return np.array([distance_to_hull(hull, (x, y)) for x, y in xy.tolist()])
    a, b = _edges(hull)
    ex = (b[:, 0] - a[:, 0])[None, :]
    ey = (b[:, 1] - a[:, 1])[None, :]
    px = xy[:, 0, None] - a[None, :, 0]  # (m, n)
    py = xy[:, 1, None] - a[None, :, 1]
    # _cross(a, b, p), the same operations: (b - a) x (p - a)
    inside = ((ex * py - ey * px) > 0.0).all(axis=1)
    length2 = ex * ex + ey * ey
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.minimum(np.maximum((px * ex + py * ey) / length2, 0.0), 1.0)
    t = np.where(length2 == 0.0, 0.0, t)
    best = np.hypot(px - t * ex, py - t * ey).min(axis=1)
    return np.where(inside, 0.0, best)

"""Track-to-track fusion of several robots' tracks: pairs by Mahalanobis gating and
``linear_sum_assignment``, fused by covariance intersection (CI), which stays consistent
whatever the unknown correlation between the robots' errors (docs/sensing.md, "Fusion").

Positions carry a covariance; velocities, which the wire's tracks carry without one, are
blended with the same weight ω.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal, NamedTuple

import numpy as np
from scipy.optimize import minimize_scalar

from fleet.control.types import FloatArray
from fleet.perception.tracker import CHI2_2DOF_999, assign

Criterion = Literal["trace", "det"]


class TrackView(NamedTuple):
    """One robot's estimate of one target: position ``xy`` (2,) m, velocity ``v`` (2,) m/s,
    position covariance ``P`` (2, 2) m^2, and the robots whose tracks it holds."""

    xy: FloatArray
    v: FloatArray
    P: FloatArray
    sources: tuple[str, ...]


def covariance_intersection(
    a: TrackView, b: TrackView, criterion: Criterion = "trace"
) -> tuple[TrackView, float]:
    """The CI fusion of ``a`` and ``b``: P^-1 = ω Pa^-1 + (1 - ω) Pb^-1 and
    x = P (ω Pa^-1 xa + (1 - ω) Pb^-1 xb), with ω in [0, 1] chosen to minimise the trace (or
    the determinant) of P. Returns the fused view and ω."""
    Ia, Ib = np.linalg.inv(a.P), np.linalg.inv(b.P)

    def size(w: float) -> float:
        P = np.linalg.inv(w * Ia + (1.0 - w) * Ib)
        return float(np.trace(P) if criterion == "trace" else np.linalg.det(P))

    best = minimize_scalar(size, bounds=(0.0, 1.0), method="bounded", options={"xatol": 1e-4})
    w = float(best.x)
    for edge in (0.0, 1.0):  # the bounded search never tries its ends
        if size(edge) < size(w):
            w = edge
    P = np.linalg.inv(w * Ia + (1.0 - w) * Ib)
    xy = P @ (w * Ia @ a.xy + (1.0 - w) * Ib @ b.xy)
    v = w * a.v + (1.0 - w) * b.v
    return TrackView(xy, v, 0.5 * (P + P.T), (*a.sources, *b.sources)), w


def _distances(a: Sequence[TrackView], b: Sequence[TrackView]) -> FloatArray:
    """(len a, len b) squared Mahalanobis distances between the views' positions, with the
    sum of their covariances (the most a pair's difference spreads, errors uncorrelated)."""
    out = np.empty((len(a), len(b)))
    for i, x in enumerate(a):
        for j, y in enumerate(b):
            d = x.xy - y.xy
            out[i, j] = float(d @ np.linalg.solve(x.P + y.P, d))
    return out


def fuse(
    views: Sequence[Sequence[TrackView]],
    gate: float = CHI2_2DOF_999,
    criterion: Criterion = "trace",
) -> list[TrackView]:
    """One picture from several robots' tracks, the first robot's (its own) first: each next
    robot's tracks are paired with the picture so far within ``gate`` (each track with one at
    most), the pairs fused by CI, the rest added. Deterministic for a given order."""
    fused: list[TrackView] = []
    for tracks in views:
        rows, cols = assign(_distances(fused, tracks), gate)
        paired = dict(zip(rows.tolist(), cols.tolist(), strict=True))
        for i, j in paired.items():
            fused[i] = covariance_intersection(fused[i], tracks[j], criterion)[0]
        taken = set(paired.values())
        fused.extend(t for j, t in enumerate(tracks) if j not in taken)
    return fused

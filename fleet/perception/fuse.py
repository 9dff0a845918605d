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


def _information(P: FloatArray) -> tuple[float, float, float]:
    """The inverse of the 2x2 covariance ``P`` as (xx, xy, yy)."""
    a, b, d = float(P[0, 0]), float(P[0, 1]), float(P[1, 1])
    det = a * d - b * b
    return d / det, -b / det, a / det


def covariance_intersection(
    a: TrackView, b: TrackView, criterion: Criterion = "trace"
) -> tuple[TrackView, float]:
    """The CI fusion of ``a`` and ``b``: P^-1 = ω Pa^-1 + (1 - ω) Pb^-1 and
    x = P (ω Pa^-1 xa + (1 - ω) Pb^-1 xb), with ω in [0, 1] chosen by
    ``minimize_scalar`` to minimise the trace (or the determinant) of P, in closed form for a
    2x2 (trace P = (i_xx + i_yy) / det I, det P = 1 / det I). Returns the fused view and ω."""
    ia, ib = _information(a.P), _information(b.P)

    def size(w: float) -> float:
        xx, xy, yy = (w * p + (1.0 - w) * q for p, q in zip(ia, ib, strict=True))
        det = xx * yy - xy * xy
        return (xx + yy) / det if criterion == "trace" else 1.0 / det

    best = minimize_scalar(size, bounds=(0.0, 1.0), method="bounded", options={"xatol": 1e-3})
    w = min((float(best.x), 0.0, 1.0), key=size)  # the bounded search never tries its ends
    Ia = np.array([[ia[0], ia[1]], [ia[1], ia[2]]])
    Ib = np.array([[ib[0], ib[1]], [ib[1], ib[2]]])
    P = np.linalg.inv(w * Ia + (1.0 - w) * Ib)
    xy = P @ (w * Ia @ a.xy + (1.0 - w) * Ib @ b.xy)
    v = w * a.v + (1.0 - w) * b.v
    return TrackView(xy, v, 0.5 * (P + P.T), (*a.sources, *b.sources)), w


def _distances(a: Sequence[TrackView], b: Sequence[TrackView]) -> FloatArray:
    """(len a, len b) squared Mahalanobis distances between the views' positions, with the
    sum of their covariances (the most a pair's difference spreads, errors uncorrelated)."""
    if not a or not b:
        return np.empty((len(a), len(b)))
    xa, xb = np.array([v.xy for v in a]), np.array([v.xy for v in b])
    Pa, Pb = np.array([v.P for v in a]), np.array([v.P for v in b])
    d = xa[:, None, :] - xb[None, :, :]
    S = Pa[:, None] + Pb[None, :]
    sxx, sxy, syy = S[..., 0, 0], S[..., 0, 1], S[..., 1, 1]
    dx, dy = d[..., 0], d[..., 1]
    out: FloatArray = (syy * dx * dx - 2.0 * sxy * dx * dy + sxx * dy * dy) / (
        sxx * syy - sxy * sxy
    )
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

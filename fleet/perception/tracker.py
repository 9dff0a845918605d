"""A multi-target tracker: constant-velocity Kalman filters (:mod:`fleet.perception.kalman`),
gated global-nearest-neighbour association (``scipy.optimize.linear_sum_assignment`` on
squared Mahalanobis distances, a chi-square gate), birth M of N and death after a coast.

Deterministic: the same detections give the same tracks and ids. docs/sensing.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from fleet.control.types import FloatArray
from fleet.perception import kalman

CHI2_2DOF_999 = 13.82
"""The chi-square value with 2 degrees of freedom that a right pairing stays under 99.9 % of
the time (at 99 %, 9.21, a young track whose velocity is still rough lost its target in the
crossing test)."""


@dataclass(frozen=True)
class TrackerParams:
    """The tracker's settings."""

    accel_psd: float = 0.1  # m^2/s^3, q: the white acceleration's spectral density per axis
    gate: float = CHI2_2DOF_999  # squared Mahalanobis distance beyond which a pair is refused
    confirm_hits: int = 3  # M: a tentative track is confirmed after M updates ...
    confirm_scans: int = 5  # ... within its first N scans, else dropped
    max_coast: float = 1.0  # s without an update after which a confirmed track dies
    birth_speed_sigma: float = 0.7  # m/s, a new track's velocity std dev per axis


class TrackEstimate(NamedTuple):
    """One track after a scan: ``x`` (4,) = x, y (m), vx, vy (m/s), ``P`` (4, 4) its
    covariance."""

    id: int
    x: FloatArray
    P: FloatArray
    confirmed: bool


def _covariances(sigma: FloatArray) -> FloatArray:
    """(n, 2, 2) isotropic covariances of std devs ``sigma`` (n,), m."""
    return (sigma**2)[:, None, None] * np.eye(2)[None]


def assign(cost: FloatArray, gate: float) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Rows and columns of the pairs of least total ``cost`` (n, m), each within ``gate``: the
    matrix is widened by a miss per row at the gate's cost, so a row is left unpaired rather
    than paired beyond the gate."""
    n, m = cost.shape
    if n == 0 or m == 0:
        empty = np.empty(0, dtype=np.intp)
        return empty, empty
    big = 1e9
    wide = np.full((n, m + n), big)
    wide[:, :m] = np.where(cost <= gate, cost, big)
    wide[np.arange(n), m + np.arange(n)] = gate
    rows, cols = linear_sum_assignment(wide)
    keep = (cols < m) & (wide[rows, np.minimum(cols, m - 1)] <= gate)
    return rows[keep], cols[keep]


class Tracker:
    """Tracks of one sensor: call :meth:`step` with each scan's detections, in time order."""

    def __init__(self, params: TrackerParams = TrackerParams()) -> None:
        self.params = params
        self.X = np.empty((0, 4))
        self.P = np.empty((0, 4, 4))
        self.ids = np.empty(0, dtype=np.int64)
        self.hits = np.empty(0, dtype=np.int64)  # updates since birth
        self.scans = np.empty(0, dtype=np.int64)  # scans since birth, the birth's included
        self.updated = np.empty(0)  # s, the stamp of the last update
        self.confirmed = np.empty(0, dtype=bool)
        self.stamp: float | None = None
        self._next_id = 1

    def step(self, stamp: float, z: FloatArray, sigma: FloatArray) -> list[TrackEstimate]:
        """Take in one scan's detections at ``stamp`` (s): positions ``z`` (m, 2) with std
        devs ``sigma`` (m,), m. Returns every track, tentative ones included, by id."""
        p = self.params
        if self.stamp is not None and len(self.X):
            self.X, self.P = kalman.predict(self.X, self.P, stamp - self.stamp, p.accel_psd)
        self.stamp = stamp
        R = _covariances(sigma)
        d2 = kalman.mahalanobis(self.X, self.P, z, R)
        rows, cols = assign(d2, p.gate)
        if len(rows):
            self.X[rows], self.P[rows] = kalman.update(self.X[rows], self.P[rows], z[cols], R[cols])
            self.hits[rows] += 1
            self.updated[rows] = stamp
        self.scans += 1
        self.confirmed |= self.hits >= p.confirm_hits
        self._bury(stamp)
        # a detection within the gate of a track it was not given is that track's, not a new one
        free = np.ones(len(z), dtype=bool)
        free[cols] = False
        if len(d2):
            free &= d2.min(axis=0) > p.gate
        self._birth(stamp, z[free], R[free])
        return self.estimates()

    def _bury(self, stamp: float) -> None:
        p = self.params
        failed = ~self.confirmed & (self.scans >= p.confirm_scans)
        lost = self.confirmed & (stamp - self.updated > p.max_coast)
        keep = ~(failed | lost)
        for name in ("X", "P", "ids", "hits", "scans", "updated", "confirmed"):
            setattr(self, name, getattr(self, name)[keep])

    def _birth(self, stamp: float, z: FloatArray, R: FloatArray) -> None:
        n = len(z)
        X, P = kalman.initial(z, R, self.params.birth_speed_sigma)
        new_ids = np.arange(self._next_id, self._next_id + n, dtype=np.int64)
        self._next_id += n
        self.X = np.concatenate((self.X, X))
        self.P = np.concatenate((self.P, P))
        self.ids = np.concatenate((self.ids, new_ids))
        self.hits = np.concatenate((self.hits, np.ones(n, dtype=np.int64)))
        self.scans = np.concatenate((self.scans, np.ones(n, dtype=np.int64)))
        self.updated = np.concatenate((self.updated, np.full(n, stamp)))
        self.confirmed = np.concatenate((self.confirmed, np.full(n, self.params.confirm_hits <= 1)))

    def estimates(self) -> list[TrackEstimate]:
        """Every track now, by id."""
        return [
            TrackEstimate(int(i), self.X[k].copy(), self.P[k].copy(), bool(self.confirmed[k]))
            for k, i in enumerate(self.ids)
        ]

    def confirmed_estimates(self) -> list[TrackEstimate]:
        """The confirmed tracks only: what a tracker publishes."""
        return [t for t in self.estimates() if t.confirmed]

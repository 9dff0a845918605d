"""A constant-velocity Kalman filter on (x, y, vx, vy), batched over tracks.

States are (n, 4) and covariances (n, 4, 4); the measurement is a position with its own
(n, 2, 2) covariance. The process noise is a continuous white acceleration of power spectral
density ``q`` (m^2/s^3) on each axis (docs/sensing.md, "The tracker").
"""

from __future__ import annotations

import numpy as np

from fleet.control.types import FloatArray

H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
"""The measurement matrix: a position."""


def transition(dt: float) -> FloatArray:
    """(4, 4) F: the state after ``dt`` s at constant velocity."""
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt
    return F


def process_noise(dt: float, q: float) -> FloatArray:
    """(4, 4) Q over ``dt`` s of a white acceleration of spectral density ``q`` (m^2/s^3)."""
    a, b, c = dt**3 / 3.0, dt**2 / 2.0, dt
    Q: FloatArray = q * np.array([[a, 0, b, 0], [0, a, 0, b], [b, 0, c, 0], [0, b, 0, c]])
    return Q


def predict(X: FloatArray, P: FloatArray, dt: float, q: float) -> tuple[FloatArray, FloatArray]:
    """Every track ``dt`` s on: ``X`` (n, 4), ``P`` (n, 4, 4)."""
    F = transition(dt)
    return X @ F.T, F @ P @ F.T + process_noise(dt, q)


def mahalanobis(X: FloatArray, P: FloatArray, Z: FloatArray, R: FloatArray) -> FloatArray:
    """(n, m) the squared Mahalanobis distance of each measurement ``Z`` (m, 2) with its
    covariance ``R`` (m, 2, 2) from each track's predicted position: y' S^-1 y, with
    S = H P H' + R (chi-square with 2 degrees of freedom for a right pairing)."""
    y = Z[None, :, :] - X[:, None, :2]  # (n, m, 2)
    S = P[:, None, :2, :2] + R[None, :, :, :]  # (n, m, 2, 2)
    a, b, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 1]
    det = a * d - b * b
    y0, y1 = y[..., 0], y[..., 1]
    result: FloatArray = (d * y0 * y0 - 2.0 * b * y0 * y1 + a * y1 * y1) / det
    return result


def update(
    X: FloatArray, P: FloatArray, Z: FloatArray, R: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Each track ``k`` updated with its own measurement ``Z[k]`` (n, 2) of covariance
    ``R[k]`` (n, 2, 2); the covariance in Joseph form, kept symmetric."""
    S = P[:, :2, :2] + R
    K = P[:, :, :2] @ np.linalg.inv(S)  # (n, 4, 2): P H' S^-1
    y = Z - X[:, :2]
    X_new = X + np.einsum("nij,nj->ni", K, y)
    A = np.eye(4)[None] - K @ H[None]
    P_new = A @ P @ A.transpose(0, 2, 1) + K @ R @ K.transpose(0, 2, 1)
    return X_new, 0.5 * (P_new + P_new.transpose(0, 2, 1))


def initial(Z: FloatArray, R: FloatArray, speed_sigma: float) -> tuple[FloatArray, FloatArray]:
    """New tracks at the measurements ``Z`` (n, 2), still, with the measurements' covariance
    ``R`` (n, 2, 2) on the position and ``speed_sigma`` (m/s) per axis on the velocity."""
    n = len(Z)
    X = np.zeros((n, 4))
    X[:, :2] = Z
    P = np.zeros((n, 4, 4))
    P[:, :2, :2] = R
    P[:, 2, 2] = P[:, 3, 3] = speed_sigma**2
    return X, P

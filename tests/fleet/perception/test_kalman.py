"""The constant-velocity Kalman filter (fleet/perception/kalman.py): it converges on a
constant-velocity target and is consistent (its NEES and NIS average their dimensions)."""

from __future__ import annotations

import numpy as np
import pytest

from fleet.perception import kalman


def _run(seed: int, q: float, steps: int = 100) -> tuple[list[float], list[float], float]:
    """A target moving at a constant velocity with a small white acceleration (q), measured
    at 5 Hz with 0.03 m noise; the NEES of each step's state and the NIS of each measurement,
    and the last position error."""
    rng = np.random.default_rng(seed)
    dt, sigma = 0.2, 0.03
    truth = np.array([0.5, -1.0, 0.3, 0.1])
    R = np.array([[[sigma**2, 0.0], [0.0, sigma**2]]])
    F, Q = kalman.transition(dt), kalman.process_noise(dt, q)
    L = np.linalg.cholesky(Q)
    X, P = kalman.initial(truth[None, :2] + rng.normal(0, sigma, (1, 2)), R, 1.0)
    nees, nis = [], []
    for _ in range(steps):
        truth = F @ truth + L @ rng.standard_normal(4)
        X, P = kalman.predict(X, P, dt, q)
        z = truth[None, :2] + rng.normal(0, sigma, (1, 2))
        nis.append(float(kalman.mahalanobis(X, P, z, R)[0, 0]))
        X, P = kalman.update(X, P, z, R)
        e = X[0] - truth
        nees.append(float(e @ np.linalg.solve(P[0], e)))
    return nees, nis, float(np.hypot(*(X[0, :2] - truth[:2])))


def test_the_filter_converges_on_a_constant_velocity_target() -> None:
    _, _, error = _run(seed=1, q=1e-6)
    assert error < 0.03


def test_the_filter_is_consistent_over_seeded_runs() -> None:
    # 40 runs: the mean NEES (4 states) and NIS (2 measured) after the first second, within
    # the 99 % band of their chi-square means
    nees, nis = [], []
    for seed in range(40):
        a, b, _ = _run(seed, q=0.05)
        nees += a[5:]
        nis += b[5:]
    assert np.mean(nees) == pytest.approx(4.0, rel=0.1)
    assert np.mean(nis) == pytest.approx(2.0, rel=0.1)


def test_predict_and_update_keep_the_covariance_symmetric_and_positive() -> None:
    X, P = kalman.initial(np.zeros((3, 2)), np.tile(np.eye(2) * 0.01, (3, 1, 1)), 0.5)
    for _ in range(20):
        X, P = kalman.predict(X, P, 0.2, 0.5)
        X, P = kalman.update(X, P, np.ones((3, 2)), np.tile(np.eye(2) * 0.01, (3, 1, 1)))
    assert np.allclose(P, P.transpose(0, 2, 1))
    assert (np.linalg.eigvalsh(P) > 0).all()


def test_the_mahalanobis_distance_is_the_innovations_chi_square() -> None:
    X = np.array([[0.0, 0.0, 0.0, 0.0]])
    P = np.diag([0.04, 0.01, 1.0, 1.0])[None]
    Z = np.array([[0.2, 0.0], [0.0, 0.2]])
    R = np.zeros((2, 2, 2))
    assert kalman.mahalanobis(X, P, Z, R) == pytest.approx(np.array([[1.0, 4.0]]))

"""Track-to-track fusion (fleet/perception/fuse.py): covariance intersection is consistent
and helps; tracks of one target from several robots become one."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fleet.control.types import FloatArray
from fleet.perception.fuse import TrackView, covariance_intersection, fuse


def _view(x: float, y: float, P: FloatArray, source: str = "r1") -> TrackView:
    return TrackView(np.array([x, y]), np.zeros(2), P, (source,))


def _spd(values: list[float]) -> FloatArray:
    """A positive-definite 2x2 from three numbers: L L' + a little."""
    L = np.array([[values[0], 0.0], [values[1], values[2]]])
    P: FloatArray = L @ L.T + 1e-3 * np.eye(2)
    return P


@settings(max_examples=80, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
)
def test_ci_is_never_more_confident_than_both_inputs_together(
    a: list[float], b: list[float]
) -> None:
    Pa, Pb = _spd(a), _spd(b)
    fused, w = covariance_intersection(_view(0, 0, Pa), _view(0.1, 0, Pb))
    assert 0.0 <= w <= 1.0
    info = np.linalg.inv(fused.P)
    # P_ci^-1 <= Pa^-1 + Pb^-1 (what it would be were the errors independent) ...
    assert np.linalg.eigvalsh(np.linalg.inv(Pa) + np.linalg.inv(Pb) - info).min() >= -1e-6
    # ... and its trace is no larger than the better input's (omega = 0 or 1 is allowed)
    assert np.trace(fused.P) <= min(np.trace(Pa), np.trace(Pb)) + 1e-6


def test_ci_of_two_unbiased_views_is_closer_on_average_than_either() -> None:
    rng = np.random.default_rng(11)
    Pa = np.diag([0.04**2, 0.01**2])  # one robot sees x badly, the other y
    Pb = np.diag([0.01**2, 0.04**2])
    truth = np.array([1.0, 2.0])
    errors: dict[str, list[float]] = {"a": [], "b": [], "ci": []}
    for _ in range(400):
        za = truth + rng.multivariate_normal(np.zeros(2), Pa)
        zb = truth + rng.multivariate_normal(np.zeros(2), Pb)
        fused, _ = covariance_intersection(_view(za[0], za[1], Pa), _view(zb[0], zb[1], Pb))
        for name, z in (("a", za), ("b", zb), ("ci", fused.xy)):
            errors[name].append(float(np.hypot(*(z - truth))))
    mean = {name: float(np.mean(e)) for name, e in errors.items()}
    assert mean["ci"] < min(mean["a"], mean["b"])


def test_the_determinant_criterion_is_available_and_consistent() -> None:
    Pa, Pb = np.diag([0.04, 0.01]), np.diag([0.01, 0.04])
    fused, w = covariance_intersection(_view(0, 0, Pa), _view(0, 0, Pb), "det")
    assert abs(w - 0.5) < 1e-3  # symmetric inputs: the middle
    assert np.linalg.det(fused.P) <= min(np.linalg.det(Pa), np.linalg.det(Pb))


def test_fusing_three_robots_tracks_gives_one_track_per_target() -> None:
    P = np.eye(2) * 0.03**2
    r1 = [_view(0.0, 0.0, P, "r1"), _view(2.0, 0.0, P, "r1")]
    r2 = [_view(2.02, 0.01, P, "r2"), _view(0.01, -0.02, P, "r2")]
    r3 = [_view(-1.5, 1.0, P, "r3"), _view(0.0, 0.03, P, "r3")]  # one only r3 sees
    fused = fuse([r1, r2, r3])
    assert len(fused) == 3
    assert [v.sources for v in fused] == [("r1", "r2", "r3"), ("r1", "r2"), ("r3",)]
    assert np.allclose(fused[0].xy, [0.0, 0.0], atol=0.03)
    again = fuse([r1, r2, r3])  # deterministic
    assert all(np.array_equal(a.xy, b.xy) for a, b in zip(again, fused, strict=True))


def test_tracks_beyond_the_gate_are_not_fused() -> None:
    P = np.eye(2) * 0.02**2
    fused = fuse([[_view(0.0, 0.0, P, "r1")], [_view(0.3, 0.0, P, "r2")]])
    assert [v.sources for v in fused] == [("r1",), ("r2",)]

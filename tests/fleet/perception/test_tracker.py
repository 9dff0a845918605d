"""The multi-target tracker (fleet/perception/tracker.py): gated association that follows
two crossing targets, birth M of N, death after a coast, and the same tracks every run."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fleet.control.types import FloatArray
from fleet.perception.tracker import Tracker, TrackerParams, TrackEstimate, assign

RATE = 5.0  # Hz, the LDS's
SIGMA = 0.03  # m


def _near(tracks: list[TrackEstimate], xy: FloatArray) -> TrackEstimate:
    return min(tracks, key=lambda t: float(np.hypot(*(t.x[:2] - xy))))


def test_two_crossing_targets_keep_their_tracks() -> None:
    # A and B cross paths: they pass 0.3 m apart at t = 4 s, B on the other side after
    rng = np.random.default_rng(3)
    tracker = Tracker()
    ids: dict[str, int] = {}
    for k in range(45):
        t = k / RATE
        a = np.array([-2.0, -1.0]) + np.array([0.5, 0.25]) * t
        b = np.array([-2.3, 1.0]) + np.array([0.5, -0.25]) * t
        z = np.array([a, b]) + rng.normal(0, SIGMA, (2, 2))
        tracks = [e for e in tracker.step(t, z, np.full(2, SIGMA)) if e.confirmed]
        if k == 5:
            ids = {"a": _near(tracks, a).id, "b": _near(tracks, b).id}
        if k > 5:
            assert len(tracks) == 2
            assert _near(tracks, a).id == ids["a"]
            assert _near(tracks, b).id == ids["b"]
            assert np.hypot(*(_near(tracks, a).x[:2] - a)) < 0.1
    assert ids["a"] != ids["b"]


def test_a_track_is_born_after_m_hits_and_a_lone_false_alarm_is_not() -> None:
    tracker = Tracker(TrackerParams(confirm_hits=3, confirm_scans=5))
    target = np.array([[1.0, 1.0]])
    for k in range(2):
        assert [e.confirmed for e in tracker.step(k / RATE, target, np.full(1, SIGMA))] == [False]
    # the third hit confirms; a false alarm far off starts a tentative track
    both = np.array([[1.0, 1.0], [-2.0, 0.5]])
    tracks = tracker.step(2 / RATE, both, np.full(2, SIGMA))
    assert [(e.id, e.confirmed) for e in tracks] == [(1, True), (2, False)]
    for k in range(3, 7):  # the false alarm never comes back: dropped after N scans
        tracks = tracker.step(k / RATE, target, np.full(1, SIGMA))
    assert [e.id for e in tracks] == [1]


def test_a_track_dies_after_coasting_past_max_coast() -> None:
    tracker = Tracker(TrackerParams(max_coast=1.0))
    for k in range(5):
        tracker.step(k / RATE, np.array([[0.0, 0.0]]), np.full(1, SIGMA))
    assert len(tracker.confirmed_estimates()) == 1
    nothing = np.empty((0, 2))
    tracker.step(4 / RATE + 1.0, nothing, np.empty(0))  # exactly max_coast: still there
    assert len(tracker.estimates()) == 1
    tracker.step(4 / RATE + 1.2, nothing, np.empty(0))
    assert tracker.estimates() == []


def test_the_same_detections_give_the_same_tracks() -> None:
    rng = np.random.default_rng(5)
    scans = [rng.uniform(-3, 3, (int(rng.integers(0, 6)), 2)) for _ in range(30)]

    def run() -> list[tuple[int, list[float]]]:
        tracker = Tracker()
        out = []
        for k, z in enumerate(scans):
            out += [(e.id, e.x.tolist()) for e in tracker.step(k / RATE, z, np.full(len(z), 0.1))]
        return out

    assert run() == run()


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.lists(st.floats(0.0, 20.0), min_size=3, max_size=3),
        min_size=0,
        max_size=4,
    ),
    st.floats(0.5, 15.0),
)
def test_assignment_pairs_each_row_and_column_once_within_the_gate(
    rows: list[list[float]], gate: float
) -> None:
    cost = np.array(rows, dtype=float).reshape(-1, 3)
    r, c = assign(cost, gate)
    assert len(set(r.tolist())) == len(r)
    assert len(set(c.tolist())) == len(c)
    assert (cost[r, c] <= gate).all()
    # no pair left out that could be added: a free row and a free column within the gate
    free_r = sorted(set(range(cost.shape[0])) - set(r.tolist()))
    free_c = sorted(set(range(cost.shape[1])) - set(c.tolist()))
    if free_r and free_c:
        assert (cost[np.ix_(free_r, free_c)] > gate).all()

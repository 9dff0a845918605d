"""lab.bench.qtm_emulator: the mocap frames it streams in (Z-up, Y-up, left-handed) and the
scripted motion that ``fleet check-rig``'s tests play."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lab.bench.qtm_emulator import (
    MIRROR_Y,
    Y_UP,
    Z_UP,
    GuidedMotion,
    Matrix,
    Pose,
    rotation,
    transform,
)

POSE = Pose(100.0, 200.0, 300.0, yaw=0.5, tilt=0.1)


def _matrix(columns: list[float]) -> np.ndarray:
    matrix: np.ndarray = np.array(columns).reshape(3, 3).T  # QTM's order is column by column
    return matrix


def test_the_labs_own_frame_changes_nothing() -> None:
    position, matrix = transform(POSE, Z_UP)
    assert position == pytest.approx([100.0, 200.0, 300.0])
    assert matrix == pytest.approx(rotation(POSE))


@pytest.mark.parametrize("axes", [Y_UP, MIRROR_Y], ids=["y-up", "mirror-y"])
def test_another_frame_moves_positions_and_keeps_a_proper_rotation(axes: Matrix) -> None:
    a = np.array(axes)
    position, matrix = transform(POSE, axes)
    assert position == pytest.approx(a @ [100.0, 200.0, 300.0])
    r = _matrix(matrix)
    assert r @ r.T == pytest.approx(np.eye(3))
    assert np.linalg.det(r) == pytest.approx(1.0)  # a rotation even in a left-handed frame
    lab_forward = _matrix(rotation(POSE))[:, 0]
    assert r[:, 0] == pytest.approx(a @ lab_forward)  # the body's x axis moves with the frame


def test_y_up_puts_the_height_on_mocap_y() -> None:
    position, _ = transform(Pose(1.0, 2.0, 3.0), Y_UP)
    assert position == pytest.approx([1.0, 3.0, -2.0])


def test_the_guided_motion_pushes_x_then_y_then_turns_ccw_from_its_first_frame() -> None:
    motion = GuidedMotion(start=Pose(10.0, 20.0, yaw=0.1), distance=300.0, move=0.5, rest=1.0)
    t0 = 7.0  # the first frame a client gets: the script starts there

    def at(t: float) -> Pose:
        pose = motion(0, t0 + t)[0]
        assert pose is not None
        return pose

    assert at(0.0) == Pose(10.0, 20.0, yaw=0.1)
    assert at(0.9) == Pose(10.0, 20.0, yaw=0.1)  # still at rest
    assert (at(1.5).x, at(1.5).y) == pytest.approx((310.0, 20.0))
    assert (at(3.0).x, at(3.0).y, at(3.0).yaw) == pytest.approx((310.0, 320.0, 0.1))
    assert at(motion.duration).yaw == pytest.approx(0.1 + math.radians(60.0))
    assert 10.0 < at(1.25).x < 310.0  # moving, smoothly

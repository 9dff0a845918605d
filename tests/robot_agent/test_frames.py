"""Frames to step inputs: team order, the present mask, valid targets, unusable frames."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from fleet.wire.messages import Body, Frame
from robot_agent.frames import FrameReader, Inputs, Rejected
from tests.robot_agent.helpers import Run, make_frame

IDS = ("r1", "r2", "r3", "r4", "r5")


def robot(ident: str, x: float, y: float = 0.0, yaw: float = 0.0) -> Body:
    return Body(id=ident, kind="robot", x=x, y=y, yaw=yaw)


def target(ident: str, x: float, y: float = 0.0, valid: bool = True) -> Body:
    if not valid:
        return Body(id=ident, kind="target", x=float("nan"), y=float("nan"), valid=False)
    return Body(id=ident, kind="target", x=x, y=y)


def inputs_of(reader: FrameReader, frame: Frame) -> Inputs:
    got = reader.read(frame)
    assert isinstance(got, Inputs), got
    return got


def test_robots_come_in_team_order_whatever_the_frame_order() -> None:
    bodies = [target("t1", 0.5, 0.25)]
    bodies += [
        robot(ident, float(k), 10.0 + k, 0.1 * k) for k, ident in reversed(list(enumerate(IDS)))
    ]
    bodies.insert(3, target("t2", -0.5, 0.75))
    got = inputs_of(FrameReader(IDS, "r3"), Frame(seq=1, stamp=0.0, bodies=bodies))
    expected = np.array([[k, 10.0 + k, 0.1 * k] for k in range(5)])
    np.testing.assert_array_equal(got.robots, expected)
    assert got.present is None
    np.testing.assert_array_equal(got.targets, [[0.5, 0.25], [-0.5, 0.75]])


def test_frame_of_a_scenario_gives_its_poses_and_targets(run: Run) -> None:
    got = inputs_of(FrameReader(IDS, "r1"), make_frame(run, 100))
    np.testing.assert_array_equal(got.robots, run.robots[100])
    np.testing.assert_array_equal(got.targets, run.targets[100])
    assert got.present is None


def test_own_robot_missing_is_rejected_as_missing(run: Run) -> None:
    got = FrameReader(IDS, "r2").read(make_frame(run, 0, seq=7, absent={"r2"}))
    assert isinstance(got, Rejected)
    assert got.status == "missing"
    assert "r2" in got.reason
    assert "7" in got.reason


def test_own_robot_not_valid_is_rejected_as_invalid(run: Run) -> None:
    got = FrameReader(IDS, "r2").read(make_frame(run, 0, invalid={"r2"}))
    assert isinstance(got, Rejected)
    assert got.status == "invalid"


def test_absent_and_invalid_other_robots_are_left_out_by_the_mask(run: Run) -> None:
    got = inputs_of(FrameReader(IDS, "r1"), make_frame(run, 10, absent={"r3"}, invalid={"r4"}))
    assert got.present is not None
    np.testing.assert_array_equal(got.present, [True, True, False, False, True])
    robots = np.asarray(got.robots)
    np.testing.assert_array_equal(robots[[0, 1, 4]], run.robots[10][[0, 1, 4]])
    assert np.isnan(robots[[2, 3]]).all()


def test_invalid_targets_are_ignored(run: Run) -> None:
    got = inputs_of(FrameReader(IDS, "r1"), make_frame(run, 10, invalid={"t2"}, absent={"t4"}))
    np.testing.assert_array_equal(got.targets, run.targets[10][[0, 2]])


def test_no_valid_target_is_rejected_as_no_targets(run: Run) -> None:
    got = FrameReader(IDS, "r1").read(make_frame(run, 0, invalid={"t1", "t2"}, absent={"t3", "t4"}))
    assert isinstance(got, Rejected)
    assert got.status == "no_targets"


def test_own_robot_missing_takes_precedence_over_no_targets(run: Run) -> None:
    frame = make_frame(run, 0, absent={"r1", "t1", "t2", "t3", "t4"})
    got = FrameReader(IDS, "r1").read(frame)
    assert isinstance(got, Rejected)
    assert got.status == "missing"


def test_bodies_outside_the_team_are_ignored() -> None:
    bodies = [robot(ident, float(k)) for k, ident in enumerate(IDS)]
    bodies += [robot("r9", 99.0), target("t1", 0.0)]
    got = inputs_of(FrameReader(IDS, "r1"), Frame(seq=0, stamp=0.0, bodies=bodies))
    np.testing.assert_array_equal(np.asarray(got.robots)[:, 0], [0.0, 1.0, 2.0, 3.0, 4.0])


@pytest.mark.parametrize(
    "twice",
    [robot("r2", 42.0), robot("r1", 42.0), robot("r9", 9.0), target("t1", 3.0), target("r3", 1.0)],
    ids=["teammate", "own", "outsider", "target", "target-named-like-a-robot"],
)
def test_a_body_id_that_appears_twice_rejects_the_frame_as_invalid_naming_it(twice: Body) -> None:
    """Which of the two poses is real can't be told: no robot is steered from either."""
    bodies = [robot(ident, float(k)) for k, ident in enumerate(IDS)]
    bodies += [robot("r9", 99.0), target("t1", 0.0), twice]
    got = FrameReader(IDS, "r4").read(Frame(seq=12, stamp=0.0, bodies=bodies))
    assert got == Rejected("invalid", f"frame 12: body id {twice.id!r} appears twice")


def test_a_target_body_never_counts_as_a_robot() -> None:
    bodies = [robot(ident, float(k)) for k, ident in enumerate(IDS) if ident != "r1"]
    bodies.append(target("r1", 0.0))
    got = FrameReader(IDS, "r1").read(Frame(seq=0, stamp=0.0, bodies=bodies))
    assert isinstance(got, Rejected)
    assert got.status == "missing"


def test_reader_refuses_a_robot_outside_the_team() -> None:
    with pytest.raises(ValueError, match="r9"):
        FrameReader(IDS, "r9")


def test_reader_refuses_repeated_team_ids() -> None:
    with pytest.raises(ValueError, match="unique"):
        FrameReader(("r1", "r2", "r1"), "r1")


def test_with_a_target_radius_each_target_row_carries_its_bodys_radius() -> None:
    """The safety filter's rows: (x, y, radius), the target's own radius where the file gives
    one, the default for the others (an unknown target included); invalid ones left out."""
    bodies = [
        target("t1", 0.5, 0.25),
        robot("r1", 1.0),
        target("t2", -0.5, 0.75),
        target("t3", 0.0, valid=False),
        target("zz", 2.0, 1.0),
    ]
    reader = FrameReader(IDS[:1], "r1", target_radii={"t2": 0.4, "t3": 0.1}, target_radius=0.22)
    got = inputs_of(reader, Frame(seq=1, stamp=0.0, bodies=bodies))
    assert got.targets == [(0.5, 0.25, 0.22), (-0.5, 0.75, 0.4), (2.0, 1.0, 0.22)]
    without = inputs_of(FrameReader(IDS[:1], "r1"), Frame(seq=1, stamp=0.0, bodies=bodies))
    assert without.targets == [(0.5, 0.25), (-0.5, 0.75), (2.0, 1.0)]


def test_the_active_ids_become_a_mask_in_team_order(run: Run) -> None:
    reader = FrameReader(IDS, "r1")
    frame = make_frame(run, 100)
    active = ["r4", "r1", "intruder", "t1", "r2"]  # not team robots: ignored
    got = inputs_of(reader, msgspec.structs.replace(frame, active=active))
    assert got.active == (True, True, False, True, False)


@pytest.mark.parametrize("active", [None, list(IDS), [*reversed(IDS), "r9"]])
def test_every_robot_active_is_no_mask(run: Run, active: list[str] | None) -> None:
    frame = msgspec.structs.replace(make_frame(run, 100), active=active)
    assert inputs_of(FrameReader(IDS, "r1"), frame).active is None


def test_no_active_id_is_a_mask_of_none_active(run: Run) -> None:
    frame = msgspec.structs.replace(make_frame(run, 100), active=[])
    assert inputs_of(FrameReader(IDS, "r1"), frame).active == (False,) * 5

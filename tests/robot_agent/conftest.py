from __future__ import annotations

import pytest

from tests.robot_agent.helpers import LAB_ROOM, LAB_ROOM_HULL, Run, lockstep_run


@pytest.fixture(scope="session")
def run() -> Run:
    """A 10 s lockstep run of paper-test1: realistic frames, robots near the formation late on."""
    return lockstep_run()


@pytest.fixture(scope="session")
def lab() -> Run:
    """A 10 s lockstep run of lab-room with the paper's law: order = angular (slots (3, 2, 1,
    0)), and the safety filter changes r1's command at every frame from 99 on."""
    return lockstep_run(LAB_ROOM, LAB_ROOM_HULL)

from __future__ import annotations

import pytest

from tests.robot_agent.helpers import Run, lockstep_run


@pytest.fixture(scope="session")
def run() -> Run:
    """A 10 s lockstep run of paper-test1: realistic frames, robots near the formation late on."""
    return lockstep_run()

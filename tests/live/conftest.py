from __future__ import annotations

from collections.abc import Generator, Iterator

import pytest

from tests.live.procs import Processes


@pytest.fixture
def procs(request: pytest.FixtureRequest) -> Iterator[Processes]:
    """Processes a test starts; all ended by pid at teardown, their output shown on failure."""
    started = Processes()
    yield started
    logs = started.close()
    report = getattr(request.node, "rep_call", None)
    if report is not None and report.failed:
        print(logs)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(
    item: pytest.Item, call: pytest.CallInfo[None]
) -> Generator[None, pytest.TestReport, pytest.TestReport]:
    report = yield
    if report.when == "call":
        item.rep_call = report  # type: ignore[attr-defined]
    return report

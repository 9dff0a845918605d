"""A pytest plugin (``-p tests.fleet.security.early_import``) that makes a suite look as if its
test modules were imported an hour before their tests ran, as on a loaded machine where the
collection and the first tests of a module are minutes apart: while pytest collects,
``datetime.datetime.now()`` is an hour behind. After the collection the clock is the real one,
so whatever a test or a fixture makes (certificates) carries the time it really ran.

``test_member_clock.py`` runs ``test_member.py`` under it: a test that takes its clock at
import, rather than from the certificates it checks, fails there."""

from __future__ import annotations

import datetime
from collections.abc import Generator

import pytest

EARLY = datetime.timedelta(hours=1)
_REAL = datetime.datetime


class _Earlier(_REAL):
    @classmethod
    def now(cls, tz: datetime.tzinfo | None = None) -> _REAL:  # type: ignore[override]
        return _REAL.now(tz) - EARLY


@pytest.hookimpl(hookwrapper=True)
def pytest_collection(session: pytest.Session) -> Generator[None, None, None]:
    datetime.datetime = _Earlier  # type: ignore[misc]
    try:
        yield
    finally:
        datetime.datetime = _REAL  # type: ignore[misc]

"""No silent skips in CI: under ``FLEET_REQUIRE_NETNS=1`` (``.ci/run``) every kind of skip the
suite uses fails with its reason (``tests/conftest.py``: :func:`fail_skip_under_ci`); without it
each stays a skip. Checked on a scratch suite run by a real pytest with this repository's hooks,
one test per kind: ``pytest.skip`` in a test and in a fixture, a ``skipif`` mark, ``importorskip``
in a test and at a module's top (a collection error then); a passing test and an xfail are the
controls that the hooks leave alone. The same holds in pytest-xdist's workers (``make test``).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import ROOT
from tests.live.netns import REQUIRE

MISSING = "no_such_module_for_the_ci_skip_test"
SUITE = f'''
import pytest

@pytest.fixture
def needs_a_tool():
    pytest.skip("fixture: no tool here")

def test_passes():
    assert True

def test_skips_in_its_body():
    pytest.skip("body: nothing to run")

def test_skips_in_a_fixture(needs_a_tool):
    assert False

@pytest.mark.skipif(True, reason="mark: no systemd-analyze here")
def test_skipped_by_a_mark():
    assert False

def test_importorskip_in_the_body():
    pytest.importorskip("{MISSING}")

@pytest.mark.xfail(reason="known", strict=True)
def test_xfails():
    assert False
'''
MODULE_SKIP = f'import pytest\n\npytest.importorskip("{MISSING}")\n\ndef test_never():\n    pass\n'
# Every file's outcome in one run: a module skipped at collection fails as a collection error,
# which would otherwise stop the run before any test.
ARGS = ("--continue-on-collection-errors",)
CONFTEST = "from tests.conftest import pytest_make_collect_report, pytest_runtest_makereport\n"


def _run(
    suite: Path, required: str | None, workers: tuple[str, ...] = ()
) -> tuple[dict[str, int], str]:
    """The scratch suite's outcome counts (pytest's closing line) and its whole output, with
    ``FLEET_REQUIRE_NETNS`` set to ``required`` (None: unset), and pytest's ``workers`` flags
    (``-n 2``: in two pytest-xdist workers)."""
    # COLUMNS: pytest cuts the short summary's lines to the terminal's width, which differs
    # between a terminal, this machine's runner and CI; wide enough, each line is whole.
    environ = {k: v for k, v in os.environ.items() if k != REQUIRE} | {
        "PYTHONPATH": str(ROOT),
        "COLUMNS": "1000",
    }
    if required is not None:
        environ[REQUIRE] = required
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-p",
            "no:cacheprovider",
            "-rA",
            "-q",
            *ARGS,
            *workers,
            str(suite),
        ],
        cwd=suite,
        env=environ,
        capture_output=True,
        text=True,
        timeout=120,
    )
    closing = done.stdout.strip().splitlines()[-1]
    counts = {word: int(n) for n, word in re.findall(r"(\d+) (\w+)", closing)}
    return counts, done.stdout + done.stderr


@pytest.fixture
def suite(tmp_path: Path) -> Path:
    (tmp_path / "pytest.ini").write_text("[pytest]\n")
    (tmp_path / "conftest.py").write_text(CONFTEST)
    (tmp_path / "test_kinds.py").write_text(SUITE)
    (tmp_path / "test_module_skip.py").write_text(MODULE_SKIP)
    return tmp_path


@pytest.mark.parametrize("workers", [(), ("-n", "2")], ids=["serial", "xdist"])
def test_every_kind_of_skip_fails_under_ci_with_its_reason(
    suite: Path, workers: tuple[str, ...]
) -> None:
    counts, out = _run(suite, "1", workers)
    # a skip in a test's setup (a fixture, a mark) or at collection fails as an error
    assert counts == {"passed": 1, "failed": 2, "errors": 3, "xfailed": 1}, out
    assert "skipped" not in counts, out
    for reason in ("body: nothing to run", "fixture: no tool here", "mark: no systemd-analyze"):
        assert f"{REQUIRE} is set (CI), so this skip is a failure: {reason}" in out, out
    # importorskip's reason names the module, in the test and at the module's top
    reason = f"{REQUIRE} is set (CI), so this skip is a failure: could not import '{MISSING}'"
    in_the_body = "FAILED test_kinds.py::test_importorskip_in_the_body"
    for line in ("ERROR test_module_skip.py", in_the_body):
        assert re.search(rf"^{re.escape(line)} - {re.escape(reason)}", out, re.M), out


def test_outside_ci_a_skip_stays_a_skip(suite: Path) -> None:
    counts, out = _run(suite, None)
    assert counts == {"passed": 1, "skipped": 5, "xfailed": 1}, out

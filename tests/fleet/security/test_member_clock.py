"""The certificate tests take their clock from the certificates they make, not from the time
their module was imported (issue 22: on a loaded machine ``test_member.py`` took longer than
the certificates' 5 minutes of backdating, and failed with "ca.pem is not valid before ...")."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]


def test_the_member_tests_pass_when_their_keys_are_made_an_hour_after_the_import() -> None:
    """``test_member.py`` run with its import an hour before its tests (``early_import``);
    its command-line tests, which read the real clock in a child process, are left out."""
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-v",
            "-p",
            "no:cacheprovider",
            "-p",
            "tests.fleet.security.early_import",
            "-k",
            "not robot_guard and not the_router",
            "tests/fleet/security/test_member.py",
        ],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=ROOT,
        check=False,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]
    good = "test_member.py::test_a_good_member_passes_with_absolute_paths PASSED"
    assert good in result.stdout, result.stdout[-3000:]
    assert "test_a_certificate_not_valid_yet_names_the_clock PASSED" in result.stdout

"""``lab.viz.rerun_log``: rerun imported without its write_footer warning, in plain text."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from lab.viz.rerun_log import FOOTER_TARGET, rust_log

ROOT = Path(__file__).resolve().parents[3]


def test_the_filter_adds_the_file_sinks_errors_only_to_the_users_or_reruns_default() -> None:
    assert rust_log(None) == f"warn,{FOOTER_TARGET}=error"
    assert rust_log("") == f"warn,{FOOTER_TARGET}=error"
    assert rust_log("debug") == f"debug,{FOOTER_TARGET}=error"
    mine = f"info,{FOOTER_TARGET}=warn"  # the user asked for that target: kept
    assert rust_log(mine) == mine


def test_a_footerless_recording_logs_no_warning_and_leaves_the_environment_alone(
    tmp_path: Path,
) -> None:
    """What ``fleet record`` does (``write_footer=False``), in a process of its own whose
    stderr is a pipe, as in a ``fleet up`` log: no rerun WARN, no ANSI escape, and RUST_LOG as
    it was (unset) afterwards."""
    script = f"""
import os
import lab.viz.recording
import rerun as rr
rec = rr.RecordingStream("t")
rec.set_sinks(rr.FileSink({str(tmp_path / "x.rrd")!r}, write_footer=False))
rec.log("a", rr.Scalars(1.0))
rec.flush()
print(os.environ.get("RUST_LOG"), os.environ.get("NO_COLOR"))
"""
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT)}
    done = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert "write_footer" not in done.stderr
    assert "\x1b[" not in done.stderr
    assert done.stdout.split() == ["None", "None"]

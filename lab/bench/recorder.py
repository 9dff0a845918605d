"""``fleet bench record``: the recorder's CPU share and completeness in a live run.

Runs ``fleet up`` with 7 agents at 50 Hz (the issue's case) and reads what the recorder wrote
about itself (``record.json``: frames, gaps, CPU time of all its threads over its wall time)
next to what the bridge published (``report.json``: frames received by the monitor).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from lab.bench.transport import free_port, team_scenario
from lab.live import up


def bench_record(duration: float = 20.0, agents: int = 7) -> dict[str, object]:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"bench-{agents}.toml"
        path.write_text(team_scenario(agents, duration))
        out = Path(tmp) / "up"
        status = up.main(
            str(path),
            speed=1.0,
            out=out,
            listen=f"tcp/127.0.0.1:{free_port()}",
            fleet_name=f"benchrec{os.getpid()}",
        )
        stats = json.loads((out / up.RECORD_STATS_NAME).read_text())
        report = json.loads((out / "report.json").read_text())
        size = (out / "run.rrd").stat().st_size
    return {
        "agents": agents,
        "rate_hz": 50.0,
        "status": status,
        "frames_published": round(duration * 50.0),
        "frames_recorded": stats["frames"],
        "frame_gaps": stats["gaps"],
        "frames_seen_by_monitor": report["frames_received"],
        "recorder_cpu_percent_of_one_core": round(stats["cpu_percent"], 2),
        "recorder_wall_s": round(stats["wall_s"], 1),
        "rrd_megabytes": round(size / 1e6, 2),
    }

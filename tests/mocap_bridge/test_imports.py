"""mocap-bridge loads a source's library only when that source is chosen.

A fresh interpreter runs the bridge's ``main`` with the sim source (stopped at once: the
registry has imported every source module by then) and lists which source libraries ended up in
``sys.modules``; then it loads the other sources' libraries as choosing them does (their
vendor's ``load``), which shows that the names looked for are the ones those sources load.
"""

from __future__ import annotations

import json
import subprocess
import sys

LIBRARIES = {
    "replay": "rerun",
    "motioncapture": "motioncapture",
    "qualisys": "qtm_rt",
}

_SCRIPT = """
import json, sys

from fleet.node import exits
from fleet.node.loop import StopFlag
from fleet.node.zsession import zenoh_config
from mocap_bridge import registry
from mocap_bridge.process import main

LIBRARIES = {libraries!r}


def loaded():
    return sorted(m for m in set(LIBRARIES.values()) if m in sys.modules)


imported = loaded()
stop = StopFlag(install=False)
stop.set()
config = zenoh_config(mode="peer", listen=["tcp/127.0.0.1:0"], multicast_scouting=False)
status = main(config, "lazy-imports", source="sim", stop=stop)
ran_sim = loaded()
scanned = sorted(m for m in sys.modules if m.endswith("_source"))
for source in LIBRARIES:
    registry.vendor(source).load(f"--source {{source}}")
print(json.dumps({{"imported": imported, "ran_sim": ran_sim, "status": status,
                  "ok": exits.OK, "all_sources": loaded(), "scanned": scanned}}))
"""


def test_the_sim_source_runs_without_the_other_sources_libraries() -> None:
    run = subprocess.run(
        [sys.executable, "-c", _SCRIPT.format(libraries=LIBRARIES)],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    seen = json.loads(run.stdout.splitlines()[-1])
    assert seen["imported"] == []  # importing mocap_bridge.process
    assert seen["ran_sim"] == []  # building, starting and closing the sim source
    assert seen["status"] == seen["ok"]
    assert {f"mocap_bridge.{s}_source" for s in LIBRARIES} <= set(seen["scanned"])
    assert seen["all_sources"] == sorted(LIBRARIES.values())  # what each source loads

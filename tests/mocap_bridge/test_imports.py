"""mocap-bridge loads a source's library only when that source is chosen.

A fresh interpreter runs the bridge's ``main`` with the sim source (stopped at once) and lists
which source libraries ended up in ``sys.modules``; then it imports the other sources' modules,
which shows that the names looked for are the ones those modules load.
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
import importlib, json, sys

from fleet.node import exits
from fleet.node.loop import StopFlag
from fleet.node.zsession import zenoh_config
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
for source in LIBRARIES:
    importlib.import_module(f"mocap_bridge.{{source}}_source")
print(json.dumps({{"imported": imported, "ran_sim": ran_sim, "status": status,
                  "ok": exits.OK, "all_sources": loaded()}}))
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
    assert seen["all_sources"] == sorted(LIBRARIES.values())  # what each source module loads

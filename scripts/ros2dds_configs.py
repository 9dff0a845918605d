"""Write each robot's zenoh-bridge-ros2dds configuration from a fleet file.

Usage: .venv/bin/python scripts/ros2dds_configs.py FLEET_FILE DIR [--listen ENDPOINT]

Writes DIR/<id>.json5 for every robot of FLEET_FILE (fleet.config.ros2dds: only that robot's
/NAMESPACE/cmd_vel, listening on the robot's loopback only) and prints each path. Run it again
after editing the fleet file's namespaces or [ros2]; copy DIR/rN.json5 to robot rN.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fleet.config.loader import ConfigError, load_team
from fleet.config.ros2dds import DEFAULT_LISTEN, render


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ros2dds_configs.py", description=__doc__.split("\n")[0])
    parser.add_argument("file", metavar="FLEET_FILE")
    parser.add_argument("dir", metavar="DIR")
    parser.add_argument("--listen", default=DEFAULT_LISTEN, metavar="ENDPOINT")
    args = parser.parse_args(argv)
    try:
        team = load_team(args.file)
        files = {r.id: render(team, r.id, listen=args.listen) for r in team.robots}
    except (ConfigError, ValueError) as err:
        print(f"ros2dds_configs.py: {err}", file=sys.stderr)
        return 2
    out = Path(args.dir)
    out.mkdir(parents=True, exist_ok=True)
    for robot, text in files.items():
        path = out / f"{robot}.json5"
        path.write_text(text)
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Robots on their own computers, on one machine: each agent in its own network namespace.

The router, the bridge and the sim run in a hub namespace; each agent runs in a namespace of
its own whose only link is a veth pair to the hub (see :mod:`tests.live.netns`). The test
watches through a veth of its own to the hub. Every process announces a 0.5 s link lease
(``--lease``), so a cut link is noticed in about half a second instead of Zenoh's default
10 s. Skipped, with the reason, where network namespaces can't be made.

The robot whose link is cut is set up as on hardware (docs/hardware.md): its agent talks to a
Zenoh router on its own computer (standing for the robot's zenoh-bridge-ros2dds), which is
linked to the hub; the agent also sends ROS 2 cmd_vel, and a probe on that computer
(:mod:`tests.live.probe`) stands for the base. Cut off from the hub, the agent still reaches
its base: a zero cmd_vel within a few frame periods, then nothing.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator

import numpy as np
import pytest

from fleet.config.loader import load_scenario
from fleet.control.formation import reference_positions
from fleet.eval.metrics import FrameMeter
from fleet.wire.messages import Frame
from fleet.wire.zsession import zenoh_config
from tests.live.netns import Hosts, unavailable
from tests.live.procs import ROOT, Processes, free_port, open_when_up, unique_fleet, wait_for
from tests.live.watch import ROBOTS, Watch

SCENARIO = ROOT / "deploy" / "scenarios" / "paper-test1.toml"
LEASE = 0.5  # s, every process's link lease
CMD_TIMEOUT = 0.5  # s of sim time: the sim's default, a robot without news stops after it
SPEED = 2.0
CUT = "r3"
NAMESPACE = "tb3_3"

_WHY_NOT = unavailable()
pytestmark = pytest.mark.skipif(_WHY_NOT is not None, reason=f"no network namespaces: {_WHY_NOT}")


@pytest.fixture
def hosts() -> Iterator[Hosts]:
    with Hosts(len(ROBOTS)) as made:
        yield made


def _mean_g_error(frame: Frame, meter: FrameMeter) -> float:
    robots = np.array([[b.x, b.y] for b in frame.bodies if b.kind == "robot"])
    targets = np.array([[b.x, b.y] for b in frame.bodies if b.kind == "target"])
    return float(meter(robots, targets).g_error.mean())


def _track(watch: Watch, robot: str, since: float) -> np.ndarray:
    with watch.lock:
        frames = [f for f in watch.truth if f.stamp >= since]
    return np.array([[b.x, b.y] for f in frames for b in f.bodies if b.id == robot])


def test_agents_on_their_own_hosts_converge_survive_a_cut_link_and_rejoin(
    procs: Processes, hosts: Hosts
) -> None:
    fleet = unique_fleet("netns")
    port = free_port()
    lease = ["--lease", str(LEASE), "--no-multicast-scouting", "--fleet", fleet]
    hub = hosts.exec_prefix(hosts.hub)
    local = ["--mode", "client", "--connect", f"tcp/127.0.0.1:{port}", *lease]
    procs.start(
        "-m",
        "fleet",
        "router",
        "--listen",
        f"tcp/127.0.0.1:{port}",
        "--listen",
        f"tcp/{hosts.watch_address}:{port}",
        *[f"--listen=tcp/{hosts.hub_address(k)}:{port}" for k in range(len(ROBOTS))],
        "--no-multicast-scouting",
        "--lease",
        str(LEASE),
        prefix=hub,
    )
    scenario = load_scenario(SCENARIO)
    meter = FrameMeter(reference_positions(len(ROBOTS), scenario.control.d0), scenario.control.d)
    config = zenoh_config(
        mode="client",
        connect=[f"tcp/{hosts.watch_address}:{port}"],
        multicast_scouting=False,
        lease=LEASE,
    )
    with open_when_up(config) as session:
        watch = Watch(session, fleet)
        procs.start("-m", "mocap_bridge", "--source", "sim", *local, prefix=hub)
        k = ROBOTS.index(CUT)
        onboard = hosts.exec_prefix(hosts.hosts[k])
        local_port = free_port()
        base = f"tcp/127.0.0.1:{local_port}"  # the robot-local router, in the robot's namespace
        onboard_router = procs.start(
            "-m",
            "fleet",
            "router",
            "--listen",
            base,
            "--connect",
            f"tcp/{hosts.hub_address(k)}:{port}",
            *lease[:3],
            prefix=onboard,
        )
        wait_for(lambda: "listening on" in onboard_router.output(), 15.0, "the onboard router")
        probe = procs.start("-m", "tests.live.probe", base, NAMESPACE, prefix=onboard)
        wait_for(lambda: '"ready"' in probe.output(), 15.0, "the probe at the robot's base")
        for j, robot in enumerate(ROBOTS):
            hub_link = f"tcp/{hosts.hub_address(j)}:{port}"
            ros2 = ["--ros2-namespace", NAMESPACE] if robot == CUT else []
            procs.start(
                "-m",
                "robot_agent",
                str(SCENARIO),
                "--robot",
                robot,
                "--mode",
                "client",
                "--connect",
                base if robot == CUT else hub_link,
                *lease,
                *ros2,
                prefix=hosts.exec_prefix(hosts.hosts[j]),
            )
        procs.start(
            "-m",
            "sim",
            str(SCENARIO),
            "--speed",
            str(SPEED),
            "--start-when-alive",
            "--cmd-timeout",
            str(CMD_TIMEOUT),
            *local,
            prefix=hub,
        )
        # Convergence over the veths: the lockstep run's mean g error is 0.025 m at 10 s.
        wait_for(
            lambda: bool(watch.truth) and watch.truth[-1].stamp >= 10.0, 60.0, "10 s of sim time"
        )
        assert _mean_g_error(watch.truth[-1], meter) < 0.05
        assert watch.alive == set(ROBOTS)

        assert _twists(probe.output())[-1]["v"] != 0.0  # the base is driven
        hosts.set_link(k, up=False)
        cut_wall, cut_epoch, cut_at = time.monotonic(), time.time(), watch.truth[-1].stamp
        wait_for(lambda: CUT not in watch.alive, 2.0 * LEASE + 0.5, f"{CUT}'s token to go")
        gone_after = time.monotonic() - cut_wall
        assert gone_after <= 1.0, f"token gone {gone_after:.2f} s after the cut, not <= 1 s"
        # Its robot stands still once the sim's command timeout has run out; the others move.
        wait_for(lambda: watch.truth[-1].stamp > cut_at + 3.0, 20.0, "3 s more of sim time")
        still = _track(watch, CUT, cut_at + CMD_TIMEOUT + 0.1)
        assert np.ptp(still, axis=0).max() < 1e-9
        assert np.ptp(_track(watch, "r1", cut_at + CMD_TIMEOUT + 0.1), axis=0).max() > 1e-3
        assert watch.alive == set(ROBOTS) - {CUT}
        # On the robot's own computer, its base got one zero cmd_vel, and then nothing more.
        heard = _twists(probe.output())
        after = [m for m in heard if m["t"] > cut_epoch]
        zeros = [m for m in after if m["v"] == 0.0 and m["w"] == 0.0]
        assert len(zeros) == 1, after
        assert after[-1] is zeros[0]
        stop_after = zeros[0]["t"] - cut_epoch
        assert stop_after < 0.5, f"the zero came {stop_after:.2f} s after the cut"
        seq = watch.truth[-1].seq
        wait_for(
            lambda: all(watch.newest_frame_seq(r) > seq for r in ROBOTS if r != CUT),
            5.0,
            "the others to carry on",
        )

        hosts.set_link(k, up=True)
        back_wall = time.monotonic()
        wait_for(lambda: CUT in watch.alive, 15.0, f"{CUT}'s token to come back")
        back_at, seq = watch.truth[-1].stamp, watch.truth[-1].seq
        rejoin_after = time.monotonic() - back_wall
        wait_for(lambda: watch.newest_frame_seq(CUT) > seq, 10.0, f"{CUT}'s commands again")
        wait_for(lambda: watch.truth[-1].stamp > back_at + 6.0, 30.0, "6 s more of sim time")
        assert np.ptp(_track(watch, CUT, back_at), axis=0).max() > 1e-3
        assert _mean_g_error(watch.truth[-1], meter) < 0.05
    print(
        f"token gone {gone_after:.2f} s after the cut, zero cmd_vel at the base after "
        f"{stop_after:.2f} s; back {rejoin_after:.2f} s after link up"
    )


def _twists(output: str) -> list[dict[str, float]]:
    lines = [json.loads(line) for line in output.splitlines() if line.startswith("{")]
    return [m for m in lines if "v" in m]

"""Robots on their own computers, on one machine: each agent in its own network namespace.

The router, the bridge and the sim run in a hub namespace; each agent runs in a namespace of
its own whose only link is a veth pair to the hub (:class:`lab.bench.multihost.CutLink`, the
topology ``fleet bench multihost`` measures). The test watches through a veth of its own to the
hub. Every process announces a 0.5 s link lease (``--lease``), so a cut link is noticed in about
half a second instead of Zenoh's default 10 s. Skipped, with the reason, where network
namespaces can't be made, or failed there under ``FLEET_REQUIRE_NETNS=1`` (:mod:`tests.live.netns`).

The robot whose link is cut is set up as on hardware (docs/hardware.md): its agent talks to a
Zenoh router on its own computer (standing for the robot's zenoh-bridge-ros2dds), which is
linked to the hub; its guard there sends ROS 2 cmd_vel, and a probe on that computer
(:mod:`lab.bench.probe`) stands for the base. Cut off from the hub, the agent still reaches
its guard, and the guard its base: zero cmd_vel from then on, at the guard's steady rate.

No figure is required here: how fast the token goes, the zero comes and the robot rejoins is
what ``fleet bench multihost`` prints. Each wait below is a bound for hanging, except the one
for the token to go, which is also well below Zenoh's default 10 s lease, so that a lease that
was not applied fails.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pytest

from fleet.config.loader import load_scenario
from fleet.control.formation import reference_positions
from fleet.wire.messages import Frame
from lab.bench.multihost import CMD_TIMEOUT, CUT, LEASE, CutLink, twists
from lab.eval.metrics import FrameMeter
from tests.live.netns import Hosts, need_namespaces
from tests.live.procs import ROOT, Processes, open_when_up, unique_fleet, wait_for
from tests.live.watch import ROBOTS, Watch

SCENARIO = ROOT / "deploy" / "scenarios" / "paper-test1.toml"
TOKEN_GONE_BOUND = 10 * LEASE  # s: half Zenoh's default lease (10 s)


@pytest.fixture
def hosts() -> Iterator[Hosts]:
    need_namespaces()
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


def _sim_time(watch: Watch) -> float:
    with watch.lock:
        return watch.truth[-1].stamp if watch.truth else -1.0


def test_agents_on_their_own_hosts_converge_survive_a_cut_link_and_rejoin(
    procs: Processes, hosts: Hosts
) -> None:
    rig = CutLink(hosts, procs.start, SCENARIO, ROBOTS, unique_fleet("netns"))
    rig.start_router()
    scenario = load_scenario(SCENARIO)
    meter = FrameMeter(reference_positions(len(ROBOTS), scenario.control.d0), scenario.control.d)
    with open_when_up(rig.observer_config()) as session:
        watch = Watch(session, rig.fleet)
        probe = rig.start_fleet()
        rig.arm(session)
        # Convergence over the veths: the lockstep run's mean g error is 0.025 m at 10 s.
        wait_for(lambda: _sim_time(watch) >= 10.0, 120.0, "10 s of sim time")
        assert _mean_g_error(watch.truth[-1], meter) < 0.05
        assert watch.alive == set(ROBOTS)

        assert twists(probe.output())[-1]["v"] != 0.0  # the base is driven
        cut_epoch, cut_at = time.time(), _sim_time(watch)
        rig.set_link(up=False)
        wait_for(lambda: CUT not in watch.alive, TOKEN_GONE_BOUND, f"{CUT}'s token to go")

        def zeros_after_cut() -> list[dict[str, float]]:
            after = [m for m in twists(probe.output()) if m["t"] > cut_epoch]
            return [m for m in after if m["v"] == 0.0 and m["w"] == 0.0]

        wait_for(lambda: bool(zeros_after_cut()), 30.0, "a zero cmd_vel at the base")
        # Its robot stands still once the sim's command timeout has run out; the others move.
        wait_for(lambda: _sim_time(watch) > cut_at + 4.0, 60.0, "4 s more of sim time")
        settled = cut_at + CMD_TIMEOUT + 1.0  # the timeout, and 1 s of sim time to spare
        assert np.ptp(_track(watch, CUT, settled), axis=0).max() < 1e-9
        assert np.ptp(_track(watch, "r1", settled), axis=0).max() > 1e-3
        assert watch.alive == set(ROBOTS) - {CUT}
        # On the robot's own computer, its base got zeros from its guard, and only zeros.
        after = [m for m in twists(probe.output()) if m["t"] > cut_epoch]
        zeros = zeros_after_cut()
        stopped = after[after.index(zeros[0]) :]
        assert len(stopped) > 10  # the steady rate: a base that keeps its last cmd_vel
        assert all(m["v"] == m["w"] == 0.0 for m in stopped), stopped
        seq = watch.truth[-1].seq
        wait_for(
            lambda: all(watch.newest_frame_seq(r) > seq for r in ROBOTS if r != CUT),
            30.0,
            "the others to carry on",
        )

        rig.set_link(up=True)
        wait_for(lambda: CUT in watch.alive, 60.0, f"{CUT}'s token to come back")
        back_at, seq = _sim_time(watch), watch.truth[-1].seq
        wait_for(lambda: watch.newest_frame_seq(CUT) > seq, 60.0, f"{CUT}'s commands again")
        wait_for(lambda: _sim_time(watch) > back_at + 6.0, 60.0, "6 s more of sim time")
        assert np.ptp(_track(watch, CUT, back_at), axis=0).max() > 1e-3
        assert _mean_g_error(watch.truth[-1], meter) < 0.05

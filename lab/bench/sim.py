"""``fleet bench sim``: how much faster than real time the lockstep evaluation runs, in the
kinematic or the physics (PyBullet) world, for teams of 5, 7 and 24 robots.

Two figures per team, both simulated seconds per wall second (the real-time factor):
``world``, the world alone stepped frame by frame under fixed commands (every robot at
v = 0.2 m/s, w = 0.3 rad/s) with its poses read back each frame, what a live ``fleet-sim``
must keep up with; ``lockstep``, the whole ``fleet eval`` of the team (every agent's step, the
metrics, the world), what ``fleet eval --engine`` costs, per wall second and per second of the
process's CPU time (on a shared machine the wall figure counts the others' load too). The teams are
:func:`lab.bench.transport.team_scenario`'s: n robots on a circle around 5 walking targets.
"""

from __future__ import annotations

import time

from fleet.config.loader import decode_scenario
from fleet.config.schema import Scenario
from lab.bench.transport import team_scenario
from lab.eval.evaluate import Engine, evaluate
from sim.world import SimWorld

TEAMS = (5, 7, 24)


def _world_rtf(s: Scenario, engine: Engine) -> float:
    """Simulated s per wall s of the world alone under fixed commands."""
    steps = round(s.duration * s.rate)
    dt = 1.0 / s.rate
    world = SimWorld.from_scenario(s, engine=engine, lockstep=True)
    try:
        start = time.perf_counter()
        for _ in range(steps):
            for r in s.robots:
                world.command(r.id, 0.2, 0.3)
            world.step(dt)
            world.bodies()
        wall = time.perf_counter() - start
    finally:
        world.close()
    return s.duration / wall


def bench_sim(
    engine: Engine, duration: float = 20.0, teams: tuple[int, ...] = TEAMS
) -> dict[str, object]:
    """The real-time factors of ``engine`` for each team size (see the module's docstring)."""
    out: dict[str, object] = {"engine": engine, "duration_s": duration}
    for n in teams:
        s = decode_scenario(team_scenario(n, duration), f"bench-{n}.toml")
        start, cpu = time.perf_counter(), time.process_time()
        report = evaluate(s, engine=engine).report
        lockstep = duration / (time.perf_counter() - start)
        lockstep_cpu = duration / (time.process_time() - cpu)
        out[f"{n}_robots"] = {
            "world_rtf": round(_world_rtf(s, engine), 1),
            "lockstep_rtf": round(lockstep, 1),
            "lockstep_rtf_cpu": round(lockstep_cpu, 1),  # per s of this process's CPU time
            "physical_contacts": report.physical_contacts,
        }
    return out

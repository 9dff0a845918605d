"""The kinematic engine: exact unicycles, targets on their paths (:class:`sim.engine.Engine`).

Each robot's :class:`~sim.engine.Drive` is integrated exactly with
:func:`fleet.control.unicycle.integrate`, in one piece from the pose where the robot began to
run it: however many steps a frame takes, a command received at a frame gives the pose of one
integration over the frame period, the lockstep evaluator's, to the last bit (a pose rounded at
every step would differ by ~1e-16, and the base's truncation to 0.01 can turn that into a
different executed command later). Which command a robot runs is :mod:`sim.world`'s to say.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from fleet.config.paths import TargetPaths
from fleet.control.unicycle import Pose, integrate
from sim.engine import Drive, PathEngine, Truth, check_dt


class KinematicEngine(PathEngine):
    """Robot poses by id and the targets' paths, at one simulation time. Not thread-safe."""

    name = "kinematic"

    def __init__(self, robots: Sequence[tuple[str, Pose]], paths: TargetPaths) -> None:
        super().__init__(robots, paths)
        # robot -> (pose where its current run began, the run's Drive and step dt, steps so far)
        self._runs: dict[str, tuple[Pose, Drive, float, int]] = {}

    def step(self, commands: Mapping[str, Drive], dt: float) -> Truth:
        """Advance ``dt`` s: every robot in ``commands`` runs its drive (a zero one too, as the
        lockstep evaluator always integrated it), the others stand still."""
        check_dt(dt)
        for robot, pose in self._poses.items():
            drive = commands.get(robot)
            if drive is None:
                self._runs.pop(robot, None)
                continue
            run = self._runs.get(robot)
            if run is None or run[1] != drive or run[2] != dt:
                start, n = pose, 1
            else:
                start, n = run[0], run[3] + 1
            # n * dt: exact for n a power of two (the default 4 substeps per frame)
            self._poses[robot] = integrate(start, drive.v, drive.w, n * dt)
            self._runs[robot] = (start, drive, dt, n)
        self._time = self._time + dt
        return self.truth()

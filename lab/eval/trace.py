"""What happened in a lockstep run, frame by frame: the evaluator writes it, recordings,
series and plots read it."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from fleet.control.agent import StepResult
from fleet.control.types import FloatArray
from lab.eval.metrics import FrameMetrics


class Trace(NamedTuple):
    """Everything that happened in a lockstep run, frame by frame (for recordings and plots)."""

    times: FloatArray  # (steps,) s
    robots: FloatArray  # (steps, n_r, 3) poses at each frame, before its command acts
    targets: FloatArray  # (steps, n_t, 2)
    commands: FloatArray  # (steps, n_r, 2) v, w
    steps: list[list[StepResult]]  # [frame][robot] agent internals
    frames: list[FrameMetrics]
    contacts: list[FloatArray] | None = None  # [frame] (n, 2) engine contact points, m
    # (robot-robot, robot-target, robot-wall, robot-obstacle) of the physics steps leading to
    # that frame; None for the kinematic engine
    # (steps, n_r): whether each robot is in the active set at each frame ([[dropouts]]); None
    # when every robot is, in every frame
    active: NDArray[np.bool_] | None = None

"""The lockstep report of each (paper scenario, method), evaluated once per test session.

Both the pinned figures (``test_evaluate.py``) and the figures the docs quote
(``test_quoted_figures.py``) read these reports; evaluating each case once keeps the quick
suite quick (a scenario takes about a second). ``test_table_ii.py`` also reads the positions
of the same runs, to measure them against the paper's definitions on its own.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from fleet.config.loader import load_scenario
from lab.eval.evaluate import evaluate
from lab.eval.metrics import Report

SCENARIOS = Path(__file__).resolve().parents[3] / "deploy" / "scenarios"


class PaperRun(NamedTuple):
    report: Report
    robots: NDArray[np.float64]  # (steps, n_r, 2) m, the robots' centres at each frame
    targets: NDArray[np.float64]  # (steps, n_t, 2) m


@functools.cache
def paper_run(name: str, method: str, safety: bool = False) -> PaperRun:
    """The run of ``deploy/scenarios/NAME.toml`` in lockstep with ``control.method=METHOD``,
    the safety filter off (the paper's law as published: Table II) unless ``safety``."""
    overrides = [f"control.method={method}", f"safety.enabled={str(safety).lower()}"]
    ev = evaluate(load_scenario(SCENARIOS / f"{name}.toml", overrides))
    return PaperRun(ev.report, ev.trace.robots[..., :2].copy(), ev.trace.targets.copy())


def paper_report(name: str, method: str, safety: bool = False) -> Report:
    """The report of :func:`paper_run`."""
    return paper_run(name, method, safety).report

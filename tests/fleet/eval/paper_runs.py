"""The lockstep report of each (paper scenario, method), evaluated once per test session.

Both the pinned figures (``test_evaluate.py``) and the figures the docs quote
(``test_quoted_figures.py``) read these reports; evaluating each case once keeps the quick
suite quick (a scenario takes about a second).
"""

from __future__ import annotations

import functools
from pathlib import Path

from fleet.config.loader import load_scenario
from fleet.eval.evaluate import evaluate
from fleet.eval.metrics import Report

SCENARIOS = Path(__file__).resolve().parents[3] / "deploy" / "scenarios"


@functools.cache
def paper_report(name: str, method: str, safety: bool = False) -> Report:
    """The report of ``deploy/scenarios/NAME.toml`` in lockstep with ``control.method=METHOD``,
    the safety filter off (the paper's law as published: Table II) unless ``safety``."""
    overrides = [f"control.method={method}", f"safety.enabled={str(safety).lower()}"]
    return evaluate(load_scenario(SCENARIOS / f"{name}.toml", overrides)).report

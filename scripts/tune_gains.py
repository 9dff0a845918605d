"""Grid search of the controller gains over the paper scenarios (how the defaults were found).

Usage: .venv/bin/python scripts/tune_gains.py '{"kp": [3.0, 4.0], "ki": [0.3, 0.5]}'

Every combination of the given values (others at their defaults) runs on every paper scenario;
the score is the worst of settled e_g / 0.010 m, settled e_A / 0.015 rad and whole-run e_At /
the paper's e_At (below 1 meets every target), printed with the largest settled turn count.
"""

from __future__ import annotations

import itertools
import json
import sys
from multiprocessing import Pool
from pathlib import Path

from fleet.config.loader import load_scenario
from lab.eval.evaluate import evaluate
from lab.eval.paper import TABLE_II

FILES = sorted(Path(__file__).resolve().parent.parent.glob("deploy/scenarios/paper-*.toml"))


def score(cfg: dict[str, float]) -> tuple[dict[str, float], float, dict[str, float]]:
    overrides = [f"control.{k}={v}" for k, v in cfg.items()]
    worst = {"e_g_settled": 0.0, "e_A_settled": 0.0, "e_At_vs_paper": 0.0, "turns": 0.0}
    collisions = 0
    for path in FILES:
        r = evaluate(load_scenario(path, overrides)).report
        worst["e_g_settled"] = max(worst["e_g_settled"], r.e_g_settled)
        worst["e_A_settled"] = max(worst["e_A_settled"], r.e_A_settled)
        paper = TABLE_II[(r.scenario, r.method)].e_At
        worst["e_At_vs_paper"] = max(worst["e_At_vs_paper"], r.e_At / paper)
        worst["turns"] = max(worst["turns"], r.turns_settled)
        collisions += r.collisions
    total = max(worst["e_g_settled"] / 0.010, worst["e_A_settled"] / 0.015, worst["e_At_vs_paper"])
    return cfg, total + collisions, worst


def main() -> None:
    grid: dict[str, list[float]] = json.loads(sys.argv[1])
    cfgs = [dict(zip(grid, values, strict=True)) for values in itertools.product(*grid.values())]
    with Pool(2) as pool:
        for cfg, total, worst in sorted(pool.map(score, cfgs), key=lambda r: r[1]):
            print(f"{total:.3f}", json.dumps(cfg), {k: round(v, 4) for k, v in worst.items()})


if __name__ == "__main__":
    main()

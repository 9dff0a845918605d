"""``fleet bench groups``: the safety filter on many groups (issue 23's targets; not in CI).

The details are in docs/scenarios.md, "`lab/bench/groups.py`".
"""

from __future__ import annotations

import logging
import multiprocessing
import sys
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import msgspec

from fleet.config.loader import decode_scenario, load_scenario
from lab.eval.evaluate import evaluate
from lab.eval.groups import random_group, scenario_text
from lab.live.progress import Progress

log = logging.getLogger(__name__)

SHIPPED = Path(__file__).resolve().parents[2] / "deploy" / "scenarios"
ORDERS = ("angular", "listed")
METHODS = ("hull", "clearance")
CONFIGURATIONS: tuple[tuple[str, str], ...] = tuple((o, m) for o in ORDERS for m in METHODS)
"""(order, method) of each configuration, in the order they print."""
WORKERS_MAX = 2
CONTACT_FIELDS = ("target_contacts", "robot_contacts", "arena_violations", "obstacle_contacts")
"""The report's frame counts of a contact, each kind."""


class Task(NamedTuple):
    """One run: a shipped file (``path``) or random group ``number`` of ``seed``, in one
    configuration."""

    kind: str  # "shipped" or "random"
    order: str
    method: str
    path: str | None = None
    seed: int = 0
    number: int = 0


def tasks(seed: int, count: int, shipped: Sequence[Path] | None = None) -> list[Task]:
    """Every run of the bench: each configuration over the shipped files and the groups."""
    files = sorted(SHIPPED.glob("*.toml")) if shipped is None else list(shipped)
    out: list[Task] = []
    for order, method in CONFIGURATIONS:
        out += [Task("shipped", order, method, path=str(p)) for p in files]
        out += [Task("random", order, method, seed=seed, number=k) for k in range(count)]
    return out


def run_row(task: Task) -> dict[str, Any]:
    """Run ``task`` in lockstep with the filter on; its figures (report.json's names). Fields
    another change adds to the report (``stuck_robots``, ``stuck_s_max``, ``filter_slack_max``)
    are read with ``.get``: None when this report has none."""
    overrides = [
        f"control.method={task.method}",
        f"control.order={task.order}",
        "safety.enabled=true",
    ]
    if task.path is not None:
        scenario = load_scenario(task.path, overrides)
    else:
        group = random_group(task.seed, task.number)
        scenario = decode_scenario(scenario_text(group), f"{group.name}.toml", overrides)
    start = time.perf_counter()
    report: dict[str, Any] = msgspec.to_builtins(evaluate(scenario).report)
    wall = time.perf_counter() - start
    return {
        "set": task.kind,
        "order": task.order,
        "method": task.method,
        "scenario": report["scenario"],
        **{f: int(report[f]) for f in CONTACT_FIELDS},
        "min_robot_target_distance": report["min_robot_target_distance"],
        "min_robot_distance": report["min_robot_distance"],
        "e_g_settled": report["e_g_settled"],
        "filter_infeasible": report["filter_infeasible"],
        "filter_slack_max": report.get("filter_slack_max"),
        "stuck_robots": report.get("stuck_robots"),
        "stuck_s_max": report.get("stuck_s_max"),
        "wall_s": round(wall, 3),
    }


def _sum_or_none(values: list[Any]) -> Any:
    """The sum of ``values``, None when any run's report did not have the field."""
    return None if not values or any(v is None for v in values) else sum(values)


def _max_or_none(values: list[Any]) -> Any:
    return None if not values or any(v is None for v in values) else max(values)


def summarize_rows(rows: Iterable[dict[str, Any]]) -> dict[str, Any]:
    """The figures of one set of runs (one configuration), as the module's docstring lists."""
    rows = list(rows)
    if not rows:
        return {"groups": 0}
    contact = [r for r in rows if any(r[f] > 0 for f in CONTACT_FIELDS)]
    worst_t = min(rows, key=lambda r: r["min_robot_target_distance"])
    worst_r = min(rows, key=lambda r: r["min_robot_distance"])
    stuck = [r["stuck_robots"] for r in rows]
    return {
        "groups": len(rows),
        "groups_with_contact": len(contact),
        "contact_frames": {f: sum(r[f] for r in rows) for f in CONTACT_FIELDS},
        "min_robot_target_distance": worst_t["min_robot_target_distance"],
        "min_robot_target_distance_in": worst_t["scenario"],
        "min_robot_distance": worst_r["min_robot_distance"],
        "min_robot_distance_in": worst_r["scenario"],
        "stuck_robots": _sum_or_none(stuck),
        "groups_stuck": None if None in stuck else sum(1 for s in stuck if s > 0),
        "stuck_s_max": _max_or_none([r["stuck_s_max"] for r in rows]),
        "filter_infeasible": sum(r["filter_infeasible"] for r in rows),
        "filter_slack_max": _max_or_none([r["filter_slack_max"] for r in rows]),
        "contacts_in": [r["scenario"] for r in contact],
        "stuck_in": [r["scenario"] for r in rows if (r["stuck_robots"] or 0) > 0],
    }


def summarize(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per configuration, in :data:`CONFIGURATIONS` order: its order, method and each set's
    :func:`summarize_rows`."""
    out = []
    for order, method in CONFIGURATIONS:
        mine = [r for r in rows if (r["order"], r["method"]) == (order, method)]
        entry: dict[str, Any] = {"order": order, "method": method}
        for name in ("shipped", "random"):
            entry[name] = summarize_rows(r for r in mine if r["set"] == name)
        out.append(entry)
    return out


def bench_groups(
    count: int = 200,
    seed: int = 0,
    workers: int = WORKERS_MAX,
    shipped: Sequence[Path] | None = None,
) -> dict[str, Any]:
    """Run every :func:`tasks` run on ``workers`` processes (1 or 2: 1 runs them here) and
    summarize them; progress on stderr (a line rewritten on a terminal, else a log line every 25
    runs)."""
    if count < 0:
        raise ValueError(f"count must be >= 0, got {count}")
    if not 1 <= workers <= WORKERS_MAX:
        raise ValueError(f"workers must be 1 to {WORKERS_MAX}, got {workers}")
    todo = tasks(seed, count, shipped)
    progress = Progress(sys.stderr)
    rows: list[dict[str, Any]] = []
    start = time.perf_counter()

    def took(row: dict[str, Any]) -> None:
        rows.append(row)
        line = f"[{len(rows)}/{len(todo)}] {row['order']} {row['method']} {row['scenario']}"
        progress.update(line)
        if not progress.enabled and len(rows) % 25 == 0:  # a log, not a terminal: now and then
            log.info("bench groups: %s, %.0f s", line, time.perf_counter() - start)

    if workers == 1:
        for task in todo:
            took(run_row(task))
    else:  # spawn: fresh workers, nothing of this process's state forked into them
        with multiprocessing.get_context("spawn").Pool(workers) as pool:
            for row in pool.imap_unordered(run_row, todo):
                took(row)
    progress.done()
    wall = time.perf_counter() - start
    log.info("bench groups: %d runs in %.0f s", len(rows), wall)
    return {
        "seed": seed,
        "count": count,
        "shipped": len(todo) // len(CONFIGURATIONS) - count,
        "filter": "on",
        "workers": workers,
        "runs": len(rows),
        "wall_s": round(wall, 1),
        "run_s_mean": round(sum(r["wall_s"] for r in rows) / max(1, len(rows)), 3),
        "configurations": summarize(rows),
    }

"""``fleet bench soak``: does any process of a live fleet grow with the length of the run?

Runs ``fleet up`` (with its recorder) as a child process on a stretched scenario for a
one-minute warm-up plus ``minutes``, samples the resident memory (RSS) of every process of its
tree every few seconds, and prints each one's least-squares slope in MB per hour over the
samples after the warm-up, with its RSS at the start and the end of that window. The
issue's target: every process under 20 MB/h, 7 robots at 50 Hz for 30 minutes (paper-test3,
the default).

The details are in docs/runtime.md, "`lab/bench/soak.py`".
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import psutil  # type: ignore[import-untyped]  # pulled in by rerun-sdk; no stubs installed

from fleet.node import exits
from lab.bench.transport import free_port

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10: the same parser, as a package
    import tomli as tomllib

WARMUP_S = 60.0  # s of the run before the slope's samples
INTERVAL_S = 5.0  # s between two samples
TARGET_MB_PER_H = 20.0  # the bound, every process
DEFAULT_SCENARIO = "paper-test3"
_SCENARIOS = Path(__file__).resolve().parents[2] / "deploy" / "scenarios"


def scenario_path(name: str) -> Path:
    """A scenario file: ``name`` itself, or ``deploy/scenarios/NAME.toml``."""
    path = Path(name)
    if path.is_file():
        return path
    shipped = _SCENARIOS / f"{name}.toml"
    if shipped.is_file():
        return shipped
    raise FileNotFoundError(f"{name}: no such scenario file (nor {shipped})")


def looped_path(knots: Sequence[Sequence[float]], duration: float) -> list[list[float]]:
    """A target path ``[[t, x, y], ...]`` run forward, back, forward, ... up to ``duration``
    s (the speed on every leg is the file's); a standing target stays where it is."""
    rows = [[float(v) for v in k] for k in knots]
    t0, period = rows[0][0], rows[-1][0] - rows[0][0]
    if period <= 0.0:
        return [[0.0, rows[0][1], rows[0][2]], [duration, rows[0][1], rows[0][2]]]
    out = [list(r) for r in rows]
    leg = 1
    while out[-1][0] < duration:
        source = rows[::-1] if leg % 2 else rows
        start = out[-1][0]
        for r in source[1:]:
            offset = (rows[-1][0] - r[0]) if leg % 2 else (r[0] - t0)
            out.append([start + offset, r[1], r[2]])
        leg += 1
    return out


def stretch(raw: Mapping[str, Any], duration: float) -> dict[str, Any]:
    """The scenario table ``raw`` (as tomllib reads it) lasting ``duration`` s."""
    out = dict(raw)
    out["duration"] = duration
    out["targets"] = [
        {**t, "path": looped_path(t["path"], duration)} for t in raw.get("targets", [])
    ]
    return out


def to_toml(table: Mapping[str, Any]) -> str:
    """TOML text of a scenario table: scalars and arrays, tables, arrays of tables."""
    lines: list[str] = []
    _emit(table, [], lines)
    return "\n".join(lines) + "\n"


def _emit(table: Mapping[str, Any], prefix: list[str], lines: list[str]) -> None:
    nested = []
    for key, value in table.items():
        if isinstance(value, dict) or (
            isinstance(value, list) and value and all(isinstance(v, dict) for v in value)
        ):
            nested.append((key, value))
        else:
            lines.append(f"{_key(key)} = {_value(value)}")
    for key, value in nested:
        name = ".".join(_key(k) for k in (*prefix, key))
        if isinstance(value, dict):
            lines.append(f"[{name}]")
            _emit(value, [*prefix, key], lines)
        else:
            for item in value:
                lines.append(f"[[{name}]]")
                _emit(item, [*prefix, key], lines)


def _key(key: str) -> str:
    bare = key.replace("_", "").replace("-", "").isalnum() and key.isascii()
    return key if bare else _value(key)


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        escaped = value.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n")
        return f'"{escaped}"'
    if isinstance(value, list):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} {value!r} as TOML")


def role(cmdline: Sequence[str]) -> str:
    """The name of one process of the fleet from its command line."""
    args = list(cmdline)
    modules = [args[i + 1] for i, a in enumerate(args[:-1]) if a == "-m"]
    module = modules[0] if modules else Path(args[0]).name if args else "?"
    if module == "robot_agent":
        robot = args[args.index("--robot") + 1] if "--robot" in args[:-1] else "?"
        return f"agent {robot}"
    if module == "fleet":
        sub = args[args.index("-m") + 2] if len(args) > args.index("-m") + 2 else ""
        return {"up": "fleet up", "record": "fleet record", "router": "router"}.get(sub, sub)
    return {"mocap_bridge": "bridge", "sim": "sim"}.get(module, module)


def slope_per_hour(times_s: Sequence[float], rss_mb: Sequence[float]) -> float:
    """Least-squares slope of RSS against time, MB per hour (NaN with fewer than 2 samples)."""
    if len(times_s) < 2:
        return math.nan
    t = np.asarray(times_s, dtype=np.float64) / 3600.0
    return float(np.polyfit(t, np.asarray(rss_mb, dtype=np.float64), 1)[0])


def summarize(
    samples: Mapping[str, list[tuple[float, float]]], warmup: float
) -> dict[str, dict[str, Any]]:
    """Per process: its samples (s since the start, MB) after ``warmup`` s reduced to the
    slope (MB/h), the RSS at the window's start and end, its peak, and ``trace_mb``: the RSS
    at 11 evenly spaced samples of the window (a step shows apart from a slope)."""
    out = {}
    for name, rows in sorted(samples.items()):
        kept = [(t, m) for t, m in rows if t >= warmup]
        if not kept:
            continue
        times, mb = zip(*kept, strict=True)
        out[name] = {
            "slope_mb_per_h": round(slope_per_hour(times, mb), 2),
            "rss_start_mb": round(mb[0], 1),
            "rss_end_mb": round(mb[-1], 1),
            "rss_max_mb": round(max(mb), 1),
            "samples": len(kept),
            "trace_mb": [round(mb[round(i * (len(mb) - 1) / 10)], 1) for i in range(11)],
        }
    return out


def _sample(root: psutil.Process) -> dict[str, float]:
    """RSS (MB) of ``root`` and every process under it, by role."""
    out: dict[str, float] = {}
    try:
        procs = [root, *root.children(recursive=True)]
    except psutil.NoSuchProcess:
        return out
    for p in procs:
        try:
            name, rss = role(p.cmdline()), p.memory_info().rss / 1e6
        except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
            continue
        if name in out:  # an agent restarted: keep the newest one's
            name = f"{name} ({p.pid})"
        out[name] = rss
    return out


def bench_soak(
    minutes: float,
    scenario: str = DEFAULT_SCENARIO,
    *,
    warmup: float = WARMUP_S,
    interval: float = INTERVAL_S,
) -> dict[str, object]:
    """Run ``scenario`` live for ``warmup`` s + ``minutes`` of wall time and report every
    process's slope. The scenario is stretched to half as long again, so that a machine too
    loaded to keep real time (the sim slows down rather than drop commands) never ends the
    run early; the soak ends it with SIGINT, as Ctrl-C does (``fleet up`` exits 130)."""
    if not minutes > 0.0:
        raise ValueError(f"--minutes must be > 0, got {minutes}")
    source = scenario_path(scenario)
    raw = tomllib.loads(source.read_text())
    length = warmup + 60.0 * minutes
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"soak-{source.stem}.toml"
        path.write_text(to_toml(stretch(raw, 1.5 * length)))
        out = Path(tmp) / "up"
        argv = [sys.executable, "-m", "fleet", "up", str(path), "--out", str(out)]
        argv += ["--listen", f"tcp/127.0.0.1:{free_port()}", "--fleet", f"soak{os.getpid()}"]
        samples: dict[str, list[tuple[float, float]]] = {}
        log = Path(tmp) / "up.log"
        with log.open("wb") as sink:
            child = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=sink)
        ended_by = "fleet up"
        try:
            root = psutil.Process(child.pid)
            start: float | None = None
            while child.poll() is None:
                now = _sample(root)
                if "sim" in now and start is None:
                    start = time.monotonic()  # the run's clock starts with the sim
                elif "sim" not in now and start is not None:
                    break  # the sim is gone: what follows is not the run
                if start is not None:
                    t = time.monotonic() - start
                    for name, mb in now.items():
                        samples.setdefault(name, []).append((t, mb))
                    if t >= length:
                        ended_by = "soak"
                        child.send_signal(signal.SIGINT)
                        break
                time.sleep(interval if start is not None else 0.5)
            child.wait(timeout=600.0)  # its report of a long run takes a while
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
        status = child.returncode
        err = log.read_text(errors="replace")
    processes = summarize(samples, warmup)
    slopes = [float(p["slope_mb_per_h"]) for p in processes.values()]
    worst = max(slopes) if slopes else math.nan
    ran = ended_by == "soak" and status == exits.INTERRUPTED
    result: dict[str, object] = {
        "scenario": raw.get("name", source.stem),
        "robots": len(raw.get("robots", [])),
        "rate_hz": raw.get("rate"),
        "minutes": minutes,
        "warmup_s": warmup,
        "interval_s": interval,
        "ended_by": ended_by,
        "status": status,
        "processes": processes,
        "max_slope_mb_per_h": worst,
        "target_mb_per_h": TARGET_MB_PER_H,
        "ok": ran and worst < TARGET_MB_PER_H,
    }
    if not ran:
        result["stderr_tail"] = err[-2000:]
    return result

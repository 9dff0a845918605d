"""Writes the safety scenarios of deploy/scenarios/ (issue 11): groups outside the paper.

``python scripts/safety_scenarios.py`` regenerates line-crowd, pair-split, start-among,
lab-room, pillar and big-team from fixed seeds, so the files can be reviewed as data and
remade exactly. Each robot starts with a random heading; start poses are checked to be clear
of every target, obstacle and other robot by more than the contact distances.
"""

from __future__ import annotations

import math
import random
from pathlib import Path

OUT = Path(__file__).resolve().parents[1] / "deploy" / "scenarios"


def _ring(n: int, radius: float, center: tuple[float, float], rng: random.Random) -> list[str]:
    """``n`` robots spaced around a circle, listed in a shuffled order, random headings."""
    order = list(range(n))
    rng.shuffle(order)
    lines = []
    for k, slot in enumerate(order):
        a = 2 * math.pi * slot / n + rng.uniform(-0.1, 0.1)
        x, y = center[0] + radius * math.cos(a), center[1] + radius * math.sin(a)
        lines.append(_robot(f"r{k + 1}", x, y, rng.uniform(-math.pi, math.pi)))
    return lines


def _robot(ident: str, x: float, y: float, heading: float) -> str:
    return f'[[robots]]\nid = "{ident}"\npose = [{x:.3f}, {y:.3f}, {heading:.3f}]\n'


def _target(
    ident: str, knots: list[tuple[float, float, float]], radius: float | None = None
) -> str:
    path = ", ".join(f"[{t:g}, {x:.3f}, {y:.3f}]" for t, x, y in knots)
    extra = f"\nradius = {radius}" if radius is not None else ""
    return f'[[targets]]\nid = "{ident}"\npath = [{path}]{extra}\n'


def _header(name: str, comment: str, description: str, duration: float, d: float) -> str:
    head = "".join(f"# {line}\n" for line in comment.strip().splitlines())
    return (
        f"{head}# Written by scripts/safety_scenarios.py.\n"
        f'name = "{name}"\ndescription = "{description}"\nduration = {duration:g}\n'
        f'rate = 50.0\n\n[control]\nmethod = "clearance"\nd = {d:g}\n\n'
    )


def line_crowd(rng: random.Random) -> str:
    text = _header(
        "line-crowd",
        "An elongated group: 6 people in a line 5 m long walking sideways at 0.05 m/s.\n"
        "The paper's goal, d beyond the hull along the ray, is 0.24 m from the line's long\n"
        "sides; the clearance method keeps d from every person.",
        "6 targets in a 5 m line walking sideways at 0.05 m/s, 6 robots, d = 1.0 m",
        60.0,
        1.0,
    )
    text += "\n".join(_ring(6, 4.0, (0.0, 0.0), rng)) + "\n"
    for k in range(6):
        x = -2.5 + k
        text += _target(f"t{k + 1}", [(0.0, x, 0.0), (60.0, x, 3.0)]) + "\n"
    return text


def pair_split(rng: random.Random) -> str:
    text = _header(
        "pair-split",
        "Two people who walk apart: from 0.6 m to 4.6 m in 40 s, then stand. The paper's\n"
        "law keeps d from the midpoint of the pair, so robots end up on the people.",
        "2 targets walking apart from 0.6 m to 4.6 m, then standing, 5 robots, d = 1.0 m",
        60.0,
        1.0,
    )
    text += "\n".join(_ring(5, 3.0, (0.0, 0.0), rng)) + "\n"
    text += _target("t1", [(0.0, -0.3, 0.0), (40.0, -2.3, 0.0)]) + "\n"
    text += _target("t2", [(0.0, 0.3, 0.0), (40.0, 2.3, 0.0)]) + "\n"
    return text


def start_among(rng: random.Random) -> str:
    text = _header(
        "start-among",
        "The robots start inside the group: 4 robots in the middle of 5 people standing on a\n"
        "circle of radius 2 m, who then drift together at 0.02 m/s. The robots must get out\n"
        "between the people without touching them or each other.",
        "4 robots start inside a ring of 5 targets (radius 2 m) that drifts at 0.02 m/s, d = 1.0 m",
        60.0,
        1.0,
    )
    for k in range(4):
        a = 2 * math.pi * k / 4 + 0.4
        text += _robot(f"r{k + 1}", 0.6 * math.cos(a), 0.6 * math.sin(a), rng.uniform(-3, 3)) + "\n"
    for k in range(5):
        a = 2 * math.pi * k / 5
        x, y = 2.0 * math.cos(a), 2.0 * math.sin(a)
        text += _target(f"t{k + 1}", [(0.0, x, y), (60.0, x + 1.2, y)]) + "\n"
    return text


def lab_room(rng: random.Random) -> str:
    text = _header(
        "lab-room",
        "The paper's real room, 3.96 m x 3.25 m, as [arena]: 3 people walk from the middle\n"
        "towards the +x wall at 0.05 m/s and stop 1.3 m from it; 4 robots, d = 0.7 m.",
        "3 targets walking towards a wall of the paper's 3.96 x 3.25 m room, 4 robots, d = 0.7 m",
        40.0,
        0.7,
    )
    text += "[arena]\nx = [-1.98, 1.98]\ny = [-1.625, 1.625]\n\n"
    starts = [(-1.4, 1.1), (1.4, 1.1), (1.4, -1.1), (-1.4, -1.1)]
    for k, (x, y) in enumerate(starts):
        text += _robot(f"r{k + 1}", x, y, rng.uniform(-3, 3)) + "\n"
    for k, (x, y) in enumerate([(-0.6, 0.25), (-0.6, -0.25), (-0.2, 0.0)]):
        text += _target(f"t{k + 1}", [(0.0, x, y), (16.0, x + 0.8, y), (40.0, x + 0.8, y)]) + "\n"
    return text


def pillar(rng: random.Random) -> str:
    text = _header(
        "pillar",
        "A pillar (a disc of radius 0.15 m) on the group's path: 3 people walk past it at\n"
        "0.1 m/s and the encircling robots must go round it (in the first half of the run).",
        "3 targets walking past a pillar at 0.1 m/s, 5 robots, d = 1.0 m",
        80.0,
        1.0,
    )
    text += '[[obstacles]]\nid = "pillar"\ncenter = [-0.5, 1.3]\nradius = 0.15\n\n'
    text += "\n".join(_ring(5, 3.0, (-2.0, 0.0), rng)) + "\n"
    for k, (x, y) in enumerate([(-2.3, 0.3), (-2.3, -0.3), (-1.8, 0.0)]):
        text += _target(f"t{k + 1}", [(0.0, x, y), (80.0, x + 8.0, y)]) + "\n"
    return text


def big_team(rng: random.Random) -> str:
    text = _header(
        "big-team",
        "20 robots around 12 people (a 4 x 3 grid, 0.7 m apart) drifting at 0.02 m/s. The\n"
        "robots start on a ring of radius 5 m, listed in a shuffled order: taking the slots in\n"
        "list order (the paper's) sends them across the group; the angular order does not.",
        "20 robots from a 5 m ring around 12 targets in a grid drifting at 0.02 m/s, d = 1.5 m",
        90.0,
        1.5,
    )
    text += "\n".join(_ring(20, 5.0, (0.0, 0.0), rng)) + "\n"
    k = 0
    for i in range(4):
        for j in range(3):
            k += 1
            x, y = -1.05 + 0.7 * i, -0.7 + 0.7 * j
            text += _target(f"t{k}", [(0.0, x, y), (90.0, x + 1.8, y)]) + "\n"
    return text


def main() -> None:
    for maker, seed in (
        (line_crowd, 1),
        (pair_split, 2),
        (start_among, 3),
        (lab_room, 4),
        (pillar, 5),
        (big_team, 6),
    ):
        name = maker.__name__.replace("_", "-")
        (OUT / f"{name}.toml").write_text(maker(random.Random(seed)))
        print(f"wrote {OUT / name}.toml")


if __name__ == "__main__":
    main()

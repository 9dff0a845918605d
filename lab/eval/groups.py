"""Random groups this project has never seen: ``fleet scenarios random`` (issue 23).

:func:`random_group` draws group ``k`` of seed ``S`` from its own stream
(``random.Random("fleet-groups/S/k")``), so a group is the same whatever ``--count`` is, and
:func:`scenario_text` writes it as a scenario file in the format of
``scripts/safety_scenarios.py``. Pure: no I/O, no numpy (``fleet scenarios`` runs on the core
install); the command writes the files.

The details are in docs/scenarios.md, "`lab/eval/groups.py`".
"""

from __future__ import annotations

import itertools
import math
import random
from typing import NamedTuple

from fleet.control.robots import DEFAULT_MODEL, MODELS

__all__ = [
    "Group",
    "random_group",
    "random_groups",
    "scenario_text",
]

TARGETS = (1, 8)
"""Targets in a group, inclusive."""
ROBOTS = (3, 10)
"""Robots in a group, inclusive."""
ASPECT_MAX = 6.0
"""The most elongated group: length / width of its rectangle, bodies included."""
SPEED_MAX = 0.15
"""m/s, the fastest a target walks (drift and split together)."""
ROBOT_SPACING = 0.6
"""m, the least distance between two robots' centres at the start."""
TARGET_SPACING = 0.6
"""m, the least distance between two targets' centres at the start (bodies 0.16 m apart)."""
RING_CLEAR = 0.3
"""m, the least gap between a robot's body and a target's at the start."""
TARGET_RADIUS = 0.22
"""m, the targets' radius: the schema's ``[safety] target_radius`` default."""
DURATION = 60.0
"""s of each group's run."""
RATE = 50.0
"""Hz."""
D_RANGE = (0.7, 1.5)
"""m, the social distance d, in steps of 0.1."""

_ROBOT_RADIUS = MODELS[DEFAULT_MODEL].body_radius
# Drawn speeds stay this far under SPEED_MAX, so that the file's knots, rounded to 1 mm, never
# give a speed above it (a rounding moves a knot by at most 0.71 mm; segments last >= 5 s).
_SPEED_DRAWN = SPEED_MAX - 0.001
_SPLIT_MIN_S = 5.0  # s: the split starts no sooner, so its knot is a segment of >= 5 s
_ROUND = 1e-3  # m: knots and poses are written to 1 mm


class Group(NamedTuple):
    """One random group, as drawn (before the file rounds it to 1 mm)."""

    name: str
    seed: int
    number: int  # the group's number k of its seed: 0, 1, ...
    d: float  # m
    aspect: float  # length / width of the group's rectangle, bodies included, in [1, 6]
    axis: float  # rad, direction of the rectangle's long side
    length: float  # m, along ``axis``, bodies included
    width: float  # m, across it
    targets: tuple[tuple[float, float], ...]  # centres at t = 0, m
    drift: tuple[float, float]  # m/s, the whole group's velocity
    split: tuple[float, float]  # m/s, added to one half from split_s on and taken from the other
    split_s: float | None  # s; None: the group does not split
    halves: tuple[int, ...]  # +1 or -1 per target: which half it walks with
    center: tuple[float, float]  # the ring's centre: the targets' mean at t = 0
    ring: float  # m, the ring's radius
    robots: tuple[tuple[float, float, float], ...]  # (x, y, heading), in file order

    def velocity(self, j: int, t: float) -> tuple[float, float]:
        """Target ``j``'s velocity at time ``t`` (s), m/s."""
        if self.split_s is None or t < self.split_s:
            return self.drift
        s = self.halves[j]
        return (self.drift[0] + s * self.split[0], self.drift[1] + s * self.split[1])

    def knots(self, j: int) -> tuple[tuple[float, float, float], ...]:
        """Target ``j``'s path ``(t, x, y)``: its start, its split (if any) and its end."""
        x, y = self.targets[j]
        times = [0.0] + ([self.split_s] if self.split_s is not None else []) + [DURATION]
        out = [(0.0, x, y)]
        for t0, t1 in itertools.pairwise(times):
            vx, vy = self.velocity(j, t0)
            x, y = x + vx * (t1 - t0), y + vy * (t1 - t0)
            out.append((t1, x, y))
        return tuple(out)


def _rng(seed: int, index: int) -> random.Random:
    """Group ``index`` of ``seed``'s own stream: a str seed is hashed with SHA-512, the same
    on every machine and Python."""
    return random.Random(f"fleet-groups/{seed}/{index}")


def _extent(points: list[tuple[float, float]], axis: float) -> tuple[float, float]:
    """The bodies' extent along ``axis`` and across it, m (centres' spread + a diameter)."""
    c, s = math.cos(axis), math.sin(axis)
    along = [x * c + y * s for x, y in points]
    across = [-x * s + y * c for x, y in points]
    diameter = 2.0 * TARGET_RADIUS
    return max(along) - min(along) + diameter, max(across) - min(across) + diameter


def _place_targets(
    rng: random.Random, n: int, aspect: float, axis: float
) -> tuple[float, float, list[tuple[float, float]]]:
    """``n`` centres at least TARGET_SPACING apart in a rectangle of the ``aspect``, bodies
    inside it, whose own extent is at most ASPECT_MAX : 1; returns (length, width, centres).
    The rectangle grows by 10% after every 200 failed draws, so a placement always comes."""
    area = n * rng.uniform(0.6, 1.6)  # m^2 of rectangle per target
    diameter = 2.0 * TARGET_RADIUS
    c, s = math.cos(axis), math.sin(axis)
    attempt = 0
    while True:
        width = max(diameter, math.sqrt(area / aspect))
        length = aspect * width
        half_l, half_w = (length - diameter) / 2.0, (width - diameter) / 2.0
        points: list[tuple[float, float]] = []
        for _ in range(50 * n):
            if len(points) == n:
                break
            u, v = rng.uniform(-half_l, half_l), rng.uniform(-half_w, half_w)
            p = (u * c - v * s, u * s + v * c)
            if all(math.dist(p, q) >= TARGET_SPACING + 2 * _ROUND for q in points):
                points.append(p)
        if len(points) == n:
            along, across = _extent(points, axis)
            if max(along, across) <= ASPECT_MAX * min(along, across):
                return length, width, points
        attempt += 1
        if attempt % 200 == 0:
            area *= 1.1


def _split_speed(drift: tuple[float, float], e: tuple[float, float], limit: float) -> float:
    """The largest s with |drift + s e| <= limit and |drift - s e| <= limit (e a unit vector,
    |drift| <= limit): s = sqrt(limit^2 - |drift|^2 + (drift . e)^2) - |drift . e|."""
    dot = drift[0] * e[0] + drift[1] * e[1]
    norm2 = drift[0] ** 2 + drift[1] ** 2
    return max(0.0, math.sqrt(max(0.0, limit**2 - norm2 + dot**2)) - abs(dot))


def _ring_angles(rng: random.Random, n: int, gap: float) -> list[float]:
    """``n`` angles uniformly on the circle, every two at least ``gap`` rad apart: ``n`` sorted
    uniform draws on a circle shortened by ``n * gap``, the k-th pushed on by ``k * gap``."""
    free = 2.0 * math.pi - n * gap
    draws = sorted(rng.uniform(0.0, free) for _ in range(n))
    start = rng.uniform(0.0, 2.0 * math.pi)
    return [start + a + k * gap for k, a in enumerate(draws)]


def random_group(seed: int, index: int) -> Group:
    """Group ``index`` (0, 1, ...) of ``seed``: the same on every call."""
    if index < 0:
        raise ValueError(f"index must be >= 0, got {index}")
    rng = _rng(seed, index)
    n_t = rng.randint(*TARGETS)
    n_r = rng.randint(*ROBOTS)
    d = round(rng.uniform(*D_RANGE), 1)
    # Compact (1) to elongated (6), log-uniform so that each doubling is as likely.
    aspect = 1.0 if n_t == 1 else math.exp(rng.uniform(0.0, math.log(ASPECT_MAX)))
    axis = rng.uniform(0.0, math.pi)
    length, width, placed = _place_targets(rng, n_t, aspect, axis)
    center = (rng.uniform(-2.0, 2.0), rng.uniform(-2.0, 2.0))
    mean = (sum(p[0] for p in placed) / n_t, sum(p[1] for p in placed) / n_t)
    targets = tuple((center[0] + x - mean[0], center[1] + y - mean[1]) for x, y in placed)

    speed = rng.uniform(0.0, _SPEED_DRAWN) if rng.random() < 0.8 else 0.0  # 1 in 5 stands
    heading = rng.uniform(-math.pi, math.pi)
    drift = (speed * math.cos(heading), speed * math.sin(heading))
    e = (math.cos(axis), math.sin(axis))  # the halves walk apart along the long axis
    split, split_s, halves = (0.0, 0.0), None, (1,) * n_t
    if n_t >= 2 and rng.random() < 0.6:
        s_max = _split_speed(drift, e, _SPEED_DRAWN)
        if s_max > 0.01:
            s = rng.uniform(0.01, s_max)
            split = (s * e[0], s * e[1])
            split_s = float(round(rng.uniform(_SPLIT_MIN_S, DURATION / 2.0)))
            along = [(x - center[0]) * e[0] + (y - center[1]) * e[1] for x, y in targets]
            order = sorted(range(n_t), key=lambda j: along[j])
            front = set(order[n_t // 2 :])
            halves = tuple(1 if j in front else -1 for j in range(n_t))

    reach = max(math.dist(p, center) for p in targets)
    ring_min = reach + TARGET_RADIUS + _ROBOT_RADIUS + RING_CLEAR
    ring_for_spacing = (ROBOT_SPACING + 0.05) * n_r / math.pi  # room for n_r well apart
    ring = max(ring_min + rng.uniform(0.0, 1.5), ring_for_spacing)
    gap = 2.0 * math.asin(min(1.0, (ROBOT_SPACING + 4 * _ROUND) / (2.0 * ring)))
    angles = _ring_angles(rng, n_r, gap)
    rng.shuffle(angles)  # listed in a random order: "listed" slots cross the group
    robots = tuple(
        (
            center[0] + ring * math.cos(a),
            center[1] + ring * math.sin(a),
            rng.uniform(-math.pi, math.pi),
        )
        for a in angles
    )
    return Group(
        name=f"random-{seed}-{index:03d}",
        seed=seed,
        number=index,
        d=d,
        aspect=aspect,
        axis=axis,
        length=length,
        width=width,
        targets=targets,
        drift=drift,
        split=split,
        split_s=split_s,
        halves=halves,
        center=center,
        ring=ring,
        robots=robots,
    )


def random_groups(seed: int, count: int) -> list[Group]:
    """Groups 0 to ``count - 1`` of ``seed``."""
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    return [random_group(seed, k) for k in range(count)]


def _mm(value: float) -> str:
    """A coordinate to 1 mm, never ``-0.000``."""
    text = f"{value:.3f}"
    return "0.000" if text == "-0.000" else text


def describe(group: Group) -> str:
    """The group in one line: the file's ``description``."""
    drift = math.hypot(*group.drift)
    split = (
        f", halves apart at {2 * math.hypot(*group.split):.2f} m/s from {group.split_s:g} s"
        if group.split_s is not None
        else ""
    )
    return (
        f"{len(group.targets)} targets ({group.aspect:.1f}:1, {group.length:.1f} x "
        f"{group.width:.1f} m) drifting at {drift:.2f} m/s{split}, {len(group.robots)} robots "
        f"on a {group.ring:.1f} m ring, d = {group.d:g} m"
    )


def scenario_text(group: Group) -> str:
    """The scenario file of ``group`` (TOML), as ``fleet scenarios random`` writes it."""
    lines = [
        f"# Written by `fleet scenarios random --seed {group.seed}`: group {group.number}.",
        "# method and order are the defaults (clearance, angular): fleet eval --method hull,",
        "# --set control.order=listed to run the paper's law or slots.",
        f'name = "{group.name}"',
        f'description = "{describe(group)}"',
        f"duration = {DURATION:g}",
        f"rate = {RATE:.1f}",
        "",
        "[control]",
        f"d = {group.d:g}",
        "",
    ]
    for k, (x, y, heading) in enumerate(group.robots):
        lines += [
            "[[robots]]",
            f'id = "r{k + 1}"',
            f"pose = [{_mm(x)}, {_mm(y)}, {heading:.3f}]",
            "",
        ]
    for j in range(len(group.targets)):
        path = ", ".join(f"[{t:g}, {_mm(x)}, {_mm(y)}]" for t, x, y in group.knots(j))
        lines += ["[[targets]]", f'id = "t{j + 1}"', f"path = [{path}]", ""]
    return "\n".join(lines)

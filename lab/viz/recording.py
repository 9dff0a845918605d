"""Rerun recordings of a run: the entity paths, the default blueprint, and a batching logger.

One ``RunLogger`` writes every recording, live (``fleet record``, fed from Zenoh) or lockstep
(``fleet eval --out``), so the two have the same entities and compare side by side. Rows are
buffered per entity and sent with ``rr.send_columns`` every ``flush_every`` frames: one call per
entity per batch instead of one ``rr.log`` per scalar. The paths are the project's interface
(docs/recording.md); every row is on two timelines, ``frame`` (the frame's seq) and
``sim_time`` (its stamp). What does not move (the arena, the obstacles) is logged once, static,
from the team's file.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa

from fleet.config.schema import Safety, Scenario, Team
from fleet.control.agent import first_frame_slots, step_numbers
from fleet.control.formation import reference_positions
from fleet.control.geometry import Point, convex_hull, hull_center, offset_curve
from fleet.control.params import Order
from fleet.control.robots import WAFFLE_PI
from fleet.control.types import FloatArray
from fleet.wire.messages import Telemetry
from lab.eval.metrics import FrameMeter
from lab.eval.trace import Trace
from lab.viz.rerun_log import import_rerun

import_rerun()  # rerun's first import, with its write_footer warning filtered (rerun_log)
import rerun as rr  # noqa: E402
import rerun.blueprint as rrb  # noqa: E402

APPLICATION = "encirclement-fleet"
FRAME = "frame"  # timeline: the frame's seq
SIM_TIME = "sim_time"  # timeline: the frame's stamp, s

WORLD = (
    "world/robots",
    "world/targets",
    "world/hull",
    "world/center",
    "world/g",
    "world/desired",
    "world/safety",
    "world/trails",
)
SCENE = ("world/arena", "world/obstacles")  # static: logged once, when the team's file has them
ROBOT_SCALARS = (
    "cmd/v",
    "cmd/w",
    "s",
    "u",
    "pid/p",
    "pid/i",
    "pid/d",
    "e_g",
    "clearance",
    "V",
    "latency_ms",
    "safety/active",
    "safety/dv",
    "safety/dw",
)
METRICS = (
    "e_A",
    "e_Amax",
    "a_rot",
    "min_clearance",
    "min_robot_distance",
    "min_target_distance",
)

ROBOT_RADIUS = WAFFLE_PI.characteristic_radius  # m, R of V_i = sqrt(v^2 + (R w)^2)
BODY_RADIUS = WAFFLE_PI.body_radius  # m, a robot's contact circle when no team file says
TARGET_RADIUS = Safety().target_radius  # m, a target's, likewise
HEADING_LENGTH = 0.35  # m, length of the heading arrow
TRAIL_SECONDS = 10.0  # s of past positions in world/trails
TRAIL_EVERY = 10  # frames between two world/trails rows

# A table of RGB triples reads better five to a row than one per line, so ruff keeps it.
_PALETTE = [
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
]  # fmt: skip
_TARGET = (120, 120, 120)
_HULL = (200, 60, 60)
_SAFETY = (60, 160, 60)
_ARENA = (40, 40, 40)
_OBSTACLE = (90, 70, 50)
_CONTACT = (230, 20, 200)
CONTACTS = "world/contacts"  # a physics engine's contact points (fleet eval --engine pybullet)


def robot_paths(robot: str) -> list[str]:
    """Every per-robot entity path of ``robot``: ``robots/{id}/...``."""
    return [f"robots/{robot}/{name}" for name in (*ROBOT_SCALARS, "status")]


def scene_paths(team: Team | None) -> list[str]:
    """The static world entities a recording of ``team`` has: ``world/arena`` when its file
    has an ``[arena]``, ``world/obstacles`` when it has ``[[obstacles]]``."""
    if team is None:
        return []
    present = (team.arena is not None, bool(team.obstacles))
    return [path for path, has in zip(SCENE, present, strict=True) if has]


def entity_paths(robot_ids: Sequence[str], team: Team | None = None) -> list[str]:
    """Every entity path a recording of this team has (docs/recording.md); the static ones
    (:func:`scene_paths`) only with the ``team`` that has them."""
    paths = list(WORLD) + scene_paths(team)
    for robot in robot_ids:
        paths += robot_paths(robot)
    return paths + [f"metrics/{m}" for m in METRICS]


def color(k: int) -> tuple[int, int, int]:
    return _PALETTE[k % len(_PALETTE)]


def blueprint(robot_ids: Sequence[str]) -> rrb.Blueprint:
    """The world large on the left; on the right, two tabs: the paper's time series (Fig. 4)
    stacked, and the safety filter's (closest distances, the filter's corrections)."""
    per_robot = [f"robots/{r}" for r in robot_ids]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(name="world", origin="world"),
            rrb.Tabs(
                rrb.Vertical(*_views(per_robot, _PAPER_VIEWS), name="paper (Fig. 4)"),
                rrb.Vertical(*_views(per_robot, _SAFETY_VIEWS), name="safety"),
                active_tab=0,
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=SIM_TIME),
        collapse_panels=True,
    )


# A time series view: its name, origin, the per-robot entity leaf it shows for every robot
# (None: none) and the fixed entities after those.
_View = tuple[str, str, str | None, tuple[str, ...]]
_PAPER_VIEWS: tuple[_View, ...] = (
    ("angular errors e_A, e_Amax (rad)", "metrics", None, ("metrics/e_A", "metrics/e_Amax")),
    ("a_rot (rad)", "metrics", None, ("metrics/a_rot",)),
    ("velocity norms V_i (m/s)", "robots", "V", ()),
    ("distance to the target hull (m)", "/", "clearance", ("metrics/min_clearance",)),
)
_SAFETY_VIEWS: tuple[_View, ...] = (
    (
        "closest robot pair, closest robot to a target (m)",
        "metrics",
        None,
        ("metrics/min_robot_distance", "metrics/min_target_distance"),
    ),
    ("safety filter: v correction dv (m/s)", "robots", "safety/dv", ()),
    ("safety filter: w correction dw (rad/s)", "robots", "safety/dw", ()),
    ("safety filter active (1) or not (0)", "robots", "safety/active", ()),
)


def _views(per_robot: Sequence[str], views: Sequence[_View]) -> list[rrb.TimeSeriesView]:
    return [
        rrb.TimeSeriesView(
            name=name,
            origin=origin,
            contents=[*(f"{p}/{leaf}" for p in per_robot if leaf is not None), *fixed],
        )
        for name, origin, leaf, fixed in views
    ]


_F32 = pa.float32()
_XY = pa.list_(pa.field("item", _F32, nullable=False), 2)
_TYPES = {
    "scalars": pa.list_(pa.float64()),
    "positions": pa.list_(_XY),
    "vectors": pa.list_(_XY),
    "origins": pa.list_(_XY),
    "strips": pa.list_(pa.field("item", pa.list_(pa.field("item", _XY, nullable=False)))),
    "colors": pa.list_(pa.uint32()),
    "radii": pa.list_(_F32),
    "labels": pa.list_(pa.string()),
}
_COMPONENT_TYPES = {
    "scalars": "Scalar",
    "positions": "Position2D",
    "origins": "Position2D",
    "vectors": "Vector2D",
    "strips": "LineStrip2D",
    "colors": "Color",
    "radii": "Radius",
    "labels": "Text",
}


def _rgba(c: tuple[int, int, int]) -> int:
    return (c[0] << 24) | (c[1] << 16) | (c[2] << 8) | 0xFF


class _Table:
    """Rows waiting to be sent: one Arrow record batch for every entity at once.

    ``rr.log`` costs tens of microseconds per call and ``rr.send_columns`` about as much per
    entity and batch; a record batch whose columns name their entity (the ``rerun:*`` field
    metadata) reaches rerun in one call, which splits it per entity. A cell is one row of one
    component; an entity without a row at some seq gets a null cell there.
    """

    def __init__(self) -> None:
        self.stamps: dict[int, float] = {}
        self.cells: dict[tuple[str, str, str], dict[int, object]] = {}

    def put(
        self, path: str, archetype: str, component: str, seq: int, stamp: float, cell: object
    ) -> None:
        self.stamps[seq] = stamp
        column = self.cells.get((path, archetype, component))
        if column is None:
            column = self.cells[(path, archetype, component)] = {}
        column[seq] = cell

    def send(self, rec: rr.RecordingStream) -> None:
        if not self.cells:
            return
        rows = sorted(self.stamps)
        nanos = np.round(np.asarray([self.stamps[q] for q in rows]) * 1e9).astype(np.int64)
        fields = [
            pa.field(FRAME, pa.int64(), metadata=_index_meta(FRAME)),
            pa.field(SIM_TIME, pa.duration("ns"), metadata=_index_meta(SIM_TIME)),
        ]
        arrays: list[pa.Array] = [pa.array(rows, pa.int64()), pa.array(nanos, pa.duration("ns"))]
        for (path, archetype, component), column in self.cells.items():
            kind = _TYPES[component]
            meta = _component_meta(path, archetype, component)
            fields.append(pa.field(f"/{path}:{archetype}:{component}", kind, metadata=meta))
            arrays.append(pa.array([column.get(q) for q in rows], kind))
        rr.send_record_batch(
            pa.RecordBatch.from_arrays(arrays, schema=pa.schema(fields)), recording=rec
        )
        self.stamps, self.cells = {}, {}


def _index_meta(name: str) -> dict[bytes, bytes]:
    return {b"rerun:kind": b"index", b"rerun:index_name": name.encode()}


def _component_meta(path: str, archetype: str, component: str) -> dict[bytes, bytes]:
    return {
        b"rerun:kind": b"data",
        b"rerun:entity_path": f"/{path}".encode(),
        b"rerun:archetype": f"rerun.archetypes.{archetype}".encode(),
        b"rerun:component": f"{archetype}:{component}".encode(),
        b"rerun:component_type": f"rerun.components.{_COMPONENT_TYPES[component]}".encode(),
    }


class RunLogger:
    """Logs one team's run into ``rec``; feed it frames, commands and telemetry in any order.

    Commands and telemetry name the frame they were computed from (``frame_seq``) and are
    logged at that frame, so feed each frame before what was computed from it. A stop without
    a frame (``frame_seq`` -1) only changes ``status``, at the newest frame. Per-robot internals
    are only logged when the agent's status is ``ok``; otherwise the status says why.

    With the ``team`` (:meth:`of` builds the logger from a scenario or a team), the arena and
    the obstacles are logged once, static; each robot's and target's circle has its own body
    radius; and the metrics use the team's slot order (``[control] order``), taken like the
    agents' from the first frame with every robot and a target. Without it: Waffle Pi bodies,
    the default target radius, the listed order. ``target_ids`` name the rows of each frame's
    ``targets`` when the frame does not (a lockstep run: the scenario's targets).
    """

    def __init__(
        self,
        rec: rr.RecordingStream,
        robot_ids: Sequence[str],
        *,
        d: float,
        d0: float,
        flush_every: int = 50,
        team: Team | None = None,
        target_ids: Sequence[str] = (),
    ) -> None:
        self.rec = rec
        self.ids = list(robot_ids)
        self.index = {rid: k for k, rid in enumerate(self.ids)}
        self.d = d
        self.flush_every = flush_every
        self.team = team
        self.target_ids = list(target_ids)
        models = {r.id: r.spec for r in team.robots} if team is not None else {}
        self.body_radii = [
            models[rid].body_radius if rid in models else BODY_RADIUS for rid in self.ids
        ]
        self._target_radius = team.safety.target_radius if team is not None else TARGET_RADIUS
        self._target_radii = dict(team.target_radii) if team is not None else {}
        self._order: Order = team.control.order if team is not None else "listed"
        self._reference = reference_positions(len(self.ids), d0)
        # Built at the first complete frame, once the slots are known (at once for "listed").
        self.meter: FrameMeter | None = self._meter(None) if self._order == "listed" else None
        self.frames = 0  # frames logged
        self._table = _Table()
        self._stamps: dict[int, float] = {}  # seq -> stamp of recent frames
        self._newest: tuple[int, float] = (0, 0.0)
        self._goals: dict[int, dict[str, tuple[Point, Point]]] = {}  # seq -> robot -> (g, desired)
        self._a_rot_seen: set[int] = set()
        self._status: dict[str, str] = {}
        self._trails: list[deque[tuple[float, float]]] = [
            deque(maxlen=int(TRAIL_SECONDS * 5) + 1) for _ in self.ids
        ]
        self._trail_stamp = -math.inf
        self._since_flush = 0
        self._log_styles()
        self._log_scene()

    @classmethod
    def of(cls, rec: rr.RecordingStream, spec: Scenario | Team, flush_every: int = 50) -> RunLogger:
        """The logger of a scenario's run (its robots, targets, d, d0, radii, arena and
        obstacles) or of a team's (a fleet file's; then each frame names its targets)."""
        team = spec if isinstance(spec, Team) else Team.of(spec)
        target_ids = [t.id for t in spec.targets] if isinstance(spec, Scenario) else []
        return cls(
            rec,
            team.ids,
            d=team.control.d,
            d0=team.control.d0,
            flush_every=flush_every,
            team=team,
            target_ids=target_ids,
        )

    def target_radius(self, target: str | None) -> float:
        """The body radius of target ``target``, m (the default one for None or an unknown id)."""
        if target is None:
            return self._target_radius
        return self._target_radii.get(target, self._target_radius)

    # -- inputs ---------------------------------------------------------------------------

    def frame(
        self,
        seq: int,
        stamp: float,
        robots: FloatArray,
        targets: FloatArray,
        target_ids: Sequence[str] | None = None,
    ) -> None:
        """A frame: ``robots`` (n_r, 3) in team order, NaN rows for robots not seen; ``targets``
        (n_t, 2), only the ones seen, named by ``target_ids`` for their radii (default: the
        logger's ``target_ids`` when there are as many). Metrics are logged when every robot
        and a target was seen (the rule of report.json)."""
        self._stamps[seq] = stamp
        if seq >= self._newest[0]:
            self._newest = (seq, stamp)
        seen = [k for k in range(len(self.ids)) if not math.isnan(robots[k, 0])]
        xy = [(float(robots[k, 0]), float(robots[k, 1])) for k in seen]
        heading = [
            (HEADING_LENGTH * math.cos(robots[k, 2]), HEADING_LENGTH * math.sin(robots[k, 2]))
            for k in seen
        ]
        self._put_points(
            "world/robots",
            seq,
            stamp,
            xy,
            [color(k) for k in seen],
            [self.ids[k] for k in seen],
            radius=[self.body_radii[k] for k in seen],
            heading=heading,
        )
        t_xy = [(float(x), float(y)) for x, y in targets]
        if target_ids is None and len(self.target_ids) == len(t_xy):
            target_ids = self.target_ids
        if target_ids is None:
            t_radii = [self._target_radius] * len(t_xy)
        elif len(target_ids) == len(t_xy):
            t_radii = [self.target_radius(name) for name in target_ids]
        else:
            raise ValueError(f"{len(t_xy)} targets, but {len(target_ids)} target ids")
        self._put_points("world/targets", seq, stamp, t_xy, [_TARGET] * len(t_xy), radius=t_radii)
        if t_xy:
            hull = convex_hull(t_xy)
            center = hull_center(hull)
            self._put_strips("world/hull", seq, stamp, [[*hull, hull[0]]], [_HULL])
            self._put_strips("world/safety", seq, stamp, [offset_curve(hull, self.d)], [_SAFETY])
            self._put_points("world/center", seq, stamp, [center], [_HULL])
        self._trail(seq, stamp, robots)
        if len(seen) == len(self.ids) and t_xy:
            if self.meter is None:  # the first complete frame: the agents' slots
                self.meter = self._meter(first_frame_slots(self._order, robots.tolist(), t_xy))
            m = self.meter(robots, np.asarray(targets, dtype=np.float64), np.asarray(t_radii))
            for k, rid in enumerate(self.ids):
                self._put_scalars(f"robots/{rid}/e_g", seq, stamp, float(m.g_error[k]))
                self._put_scalars(f"robots/{rid}/clearance", seq, stamp, float(m.clearance[k]))
            self._put_scalars("metrics/e_A", seq, stamp, m.e_A)
            self._put_scalars("metrics/e_Amax", seq, stamp, m.e_Amax)
            self._put_scalars("metrics/min_clearance", seq, stamp, float(m.clearance.min()))
            if len(self.ids) > 1:
                self._put_scalars("metrics/min_robot_distance", seq, stamp, m.min_robot_distance)
            self._put_scalars("metrics/min_target_distance", seq, stamp, m.min_target_distance)
        self.frames += 1
        self._since_flush += 1
        if self._since_flush >= self.flush_every:
            self.flush()

    def contacts(self, seq: int, stamp: float, xy: FloatArray) -> None:
        """``world/contacts``: the engine's contact points (n, 2) of the physics steps that led
        to frame ``seq`` (none: an empty row, which clears the last ones)."""
        points = [(float(x), float(y)) for x, y in xy]
        self._put_points(CONTACTS, seq, stamp, points, [_CONTACT] * len(points), radius=0.03)

    def command(self, robot: str, frame_seq: int, v: float, w: float, latency_ms: float) -> None:
        """The command computed from frame ``frame_seq``; one sent without a frame (a stop,
        ``frame_seq`` -1) or for a frame never logged is not drawn (status says why)."""
        if robot not in self.index or frame_seq not in self._stamps:
            return
        seq, stamp = frame_seq, self._stamps[frame_seq]
        self._put_scalars(f"robots/{robot}/cmd/v", seq, stamp, v)
        self._put_scalars(f"robots/{robot}/cmd/w", seq, stamp, w)
        self._put_scalars(f"robots/{robot}/V", seq, stamp, math.hypot(v, ROBOT_RADIUS * w))
        if math.isfinite(latency_ms):
            self._put_scalars(f"robots/{robot}/latency_ms", seq, stamp, latency_ms)

    def telemetry(self, robot: str, t: Telemetry) -> None:
        """``robot``'s telemetry, at the frame it was computed from (``t.frame_seq``)."""
        if robot not in self.index:
            return
        seq, stamp = self._at(t.frame_seq)
        self.status(robot, t.status if not t.reason else f"{t.status}: {t.reason}", seq, stamp)
        if t.status != "ok" or t.frame_seq not in self._stamps:
            return
        self._put_scalars(f"robots/{robot}/s", seq, stamp, t.s)
        self._put_scalars(f"robots/{robot}/u", seq, stamp, *t.u)
        for name, term in (("p", t.pid_p), ("i", t.pid_i), ("d", t.pid_d)):
            self._put_scalars(f"robots/{robot}/pid/{name}", seq, stamp, *term)
        self._put_scalars(f"robots/{robot}/safety/active", seq, stamp, float(t.safety_active))
        self._put_scalars(f"robots/{robot}/safety/dv", seq, stamp, t.safety_dv)
        self._put_scalars(f"robots/{robot}/safety/dw", seq, stamp, t.safety_dw)
        self._goals.setdefault(seq, {})[robot] = (t.g, t.desired)
        if len(self._goals[seq]) == len(self.ids):
            self._emit_goals(seq)
        if seq not in self._a_rot_seen:  # every agent reports the same a_rot for a frame
            self._a_rot_seen.add(seq)
            self._put_scalars("metrics/a_rot", seq, stamp, t.a_rot)

    def status(self, robot: str, text: str, seq: int | None = None, stamp: float = 0.0) -> None:
        """``robots/{id}/status``, logged when it changes (alive, ok, stale: ..., stopped)."""
        if robot not in self.index or self._status.get(robot) == text:
            return
        self._status[robot] = text
        if seq is None:
            seq, stamp = self._newest
        self.rec.set_time(FRAME, sequence=seq)
        self.rec.set_time(SIM_TIME, duration=stamp)
        level = rr.TextLogLevel.INFO if text.startswith(("ok", "alive")) else rr.TextLogLevel.WARN
        self.rec.log(f"robots/{robot}/status", rr.TextLog(text, level=level))

    # -- output ---------------------------------------------------------------------------

    def flush(self, final: bool = False) -> None:
        """Send every buffered row, all entities in one record batch."""
        newest = self._newest[0]
        for seq in sorted(self._goals):
            if final or seq < newest - 10:  # agents that never answered: log what came
                self._emit_goals(seq)
        self._table.send(self.rec)
        for old in [s for s in self._stamps if s < newest - 500]:
            del self._stamps[old]
        self._a_rot_seen = {s for s in self._a_rot_seen if s >= newest - 500}
        self._since_flush = 0
        if final:
            self.rec.flush()

    # -- helpers --------------------------------------------------------------------------

    def _meter(self, slots: Sequence[int] | None) -> FrameMeter:
        """The metrics of a frame, against the reference in slot order (as fleet eval's)."""
        reference = self._reference if slots is None else self._reference[list(slots)]
        team = self.team
        arena = team.arena if team is not None else None
        obstacles = team.obstacles if team is not None else ()
        return FrameMeter(
            reference,
            self.d,
            body_radii=np.asarray(self.body_radii),
            target_radius=self._target_radius,
            arena=arena.bounds if arena is not None else None,
            obstacles=tuple((o.center[0], o.center[1], o.radius) for o in obstacles),
        )

    def _at(self, frame_seq: int) -> tuple[int, float]:
        stamp = self._stamps.get(frame_seq)
        return (frame_seq, stamp) if stamp is not None else self._newest

    def _put_scalars(self, path: str, seq: int, stamp: float, *values: float) -> None:
        self._table.put(path, "Scalars", "scalars", seq, stamp, values)

    def _put_points(
        self,
        path: str,
        seq: int,
        stamp: float,
        xy: Sequence[Point],
        colors: Sequence[tuple[int, int, int]],
        labels: Sequence[str] = (),
        *,
        radius: float | Sequence[float] = 0.06,
        heading: Sequence[tuple[float, float]] = (),
    ) -> None:
        put, rgba = self._table.put, [_rgba(c) for c in colors]
        radii = [radius] * len(xy) if isinstance(radius, float) else list(radius)
        put(path, "Points2D", "positions", seq, stamp, xy)
        put(path, "Points2D", "colors", seq, stamp, rgba)
        put(path, "Points2D", "radii", seq, stamp, radii)
        if labels:
            put(path, "Points2D", "labels", seq, stamp, labels)
        if heading:
            put(path, "Arrows2D", "origins", seq, stamp, xy)
            put(path, "Arrows2D", "vectors", seq, stamp, heading)
            put(path, "Arrows2D", "colors", seq, stamp, rgba)

    def _put_strips(
        self,
        path: str,
        seq: int,
        stamp: float,
        strips: Sequence[Sequence[Point]],
        colors: Sequence[tuple[int, int, int]],
    ) -> None:
        self._table.put(path, "LineStrips2D", "strips", seq, stamp, strips)
        self._table.put(path, "LineStrips2D", "colors", seq, stamp, [_rgba(c) for c in colors])

    def _emit_goals(self, seq: int) -> None:
        goals = self._goals.pop(seq, None)
        if not goals:
            return
        stamp = self._stamps.get(seq, self._newest[1])
        order = [rid for rid in self.ids if rid in goals]
        colors = [color(self.index[rid]) for rid in order]
        self._put_points("world/g", seq, stamp, [goals[r][0] for r in order], colors, order)
        self._put_points("world/desired", seq, stamp, [goals[r][1] for r in order], colors, order)

    def _trail(self, seq: int, stamp: float, robots: FloatArray) -> None:
        if stamp - self._trail_stamp < 0.2 - 1e-9:  # trails keep a point every 0.2 s
            return
        self._trail_stamp = stamp
        for k, trail in enumerate(self._trails):
            if not math.isnan(robots[k, 0]):
                trail.append((float(robots[k, 0]), float(robots[k, 1])))
        if self.frames % TRAIL_EVERY == 0 or len(self._trails[0]) <= 1:
            strips = [list(t) for t in self._trails]
            colors = [color(k) for k in range(len(strips))]
            self._put_strips("world/trails", seq, stamp, strips, colors)

    def _log_styles(self) -> None:
        for k, rid in enumerate(self.ids):
            c = color(k)
            for name in ROBOT_SCALARS:
                width = 2 if name in ("u", "pid/p", "pid/i", "pid/d") else 1
                names = [f"{rid} x", f"{rid} y"] if width == 2 else [rid]
                lines = rr.SeriesLines(colors=[c] * width, names=names)
                self.rec.log(f"robots/{rid}/{name}", lines, static=True)
        for m in METRICS:
            self.rec.log(f"metrics/{m}", rr.SeriesLines(names=[m]), static=True)

    def _log_scene(self) -> None:
        """The arena (a closed rectangle) and the obstacles (discs of their radius), static."""
        team = self.team
        if team is None:
            return
        if team.arena is not None:
            x0, x1, y0, y1 = team.arena.bounds
            corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)]
            arena = rr.LineStrips2D([corners], colors=[_ARENA], labels=["arena"])
            self.rec.log("world/arena", arena, static=True)
        if team.obstacles:
            obstacles = rr.Points2D(
                [o.center for o in team.obstacles],
                radii=[o.radius for o in team.obstacles],
                colors=[_OBSTACLE] * len(team.obstacles),
                labels=[o.id for o in team.obstacles],
            )
            self.rec.log("world/obstacles", obstacles, static=True)


def open_recording(
    name: str,
    robot_ids: Sequence[str],
    *,
    out: Path | None = None,
    spawn: bool = False,
    connect: str | None = None,
    recording_id: str | None = None,
    footer: bool = True,
) -> rr.RecordingStream:
    """A recording stream for one run, to a file, a viewer, or both, with the blueprint.

    ``footer = False`` writes the file without rerun's manifest of every chunk, which its file
    sink otherwise holds in memory until the end (about 2.6 kB a frame, 5 robots at 50 Hz:
    the growth of ``fleet record`` in issue 12). Such a file reads in full (rerun warns that it
    has no footer); ``rerun rrd optimize FILE -o OUT`` adds the index afterwards."""
    rec = rr.RecordingStream(APPLICATION, recording_id=recording_id or name)
    sinks: list[rr.FileSink | rr.GrpcSink] = []
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(out), write_footer=footer))
    if spawn:
        rec.spawn(connect=False)
        sinks.append(rr.GrpcSink())
    elif connect is not None:
        sinks.append(rr.GrpcSink(connect))
    if sinks:
        rec.set_sinks(*sinks)
    rec.send_recording_name(name)
    rec.send_blueprint(blueprint(robot_ids))
    return rec


def log_trace(logger: RunLogger, trace: Trace) -> None:
    """A lockstep run (``fleet eval``), frame by frame, as the live recorder would see it: each
    step as the telemetry its agent would publish. Its latencies are 0: nothing travels. A
    physics run (``--engine pybullet``) also gets ``world/contacts``. A robot out of the active
    set (``[[dropouts]]``) is logged as its agent answers then: status ``inactive``, a zero
    command, no internals."""
    for k, stamp in enumerate(trace.times.tolist()):
        logger.frame(k, stamp, trace.robots[k], trace.targets[k])
        if trace.contacts is not None:
            logger.contacts(k, stamp, trace.contacts[k])
        for i, (rid, r) in enumerate(zip(logger.ids, trace.steps[k], strict=True)):
            if trace.active is not None and not trace.active[k, i]:
                reason = f"robot {rid!r} is not in the active set"  # logged once, at the change
                t = Telemetry(
                    robot=rid, seq=k, frame_seq=k, stamp=stamp, status="inactive", reason=reason
                )
            else:
                t = Telemetry(
                    robot=rid, seq=k, frame_seq=k, stamp=stamp, status="ok", **step_numbers(r)
                )
            logger.command(rid, k, t.v, t.w, 0.0)
            logger.telemetry(rid, t)
    logger.flush(final=True)

"""Planar geometry of the target surface: convex hull, its center, ray exit point, clearance.

The target surface of the paper (Sec. III, IV-C) is the convex hull of the target positions.
Everything here works on plain ``(x, y)`` float tuples: for the 3 to 100 vertices a target
group has, Python arithmetic beats NumPy's per-call overhead (measured in ``fleet bench
control``), and the step of one agent stays in the tens of microseconds.

Degenerate groups are first-class: one target (or several at the same spot) gives a
one-vertex hull, collinear targets give the two end points of their segment.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

Point = tuple[float, float]


def _cross(o: Point, a: Point, b: Point) -> float:
    """z-component of (a - o) x (b - o): > 0 when o, a, b turn counter-clockwise."""
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _chain(pts: Iterable[Point]) -> list[Point]:
    """One monotone chain: keep only strict left turns (cross product > 0), inlined for speed."""
    chain: list[Point] = []
    for p in pts:
        px, py = p
        while len(chain) >= 2:
            (ox, oy), (ax, ay) = chain[-2], chain[-1]
            if (ax - ox) * (py - oy) - (ay - oy) * (px - ox) > 0.0:
                break
            chain.pop()
        chain.append(p)
    return chain


def convex_hull(points: Iterable[Sequence[float]]) -> list[Point]:
    """Convex hull of planar points, counter-clockwise, without repeated or collinear vertices.

    Andrew's monotone chain, O(n log n). Returns one vertex for coincident points and the two
    end points for collinear ones. Chosen over ``scipy.spatial.ConvexHull`` (Qhull's
    QuickHull): measured 10x faster for the 3-10 targets of a group (4 us against 38 us),
    still faster at 100 targets, and it handles the degenerate groups Qhull rejects.

    Raises:
        ValueError: when there are no points or a coordinate is not finite.
    """
    pts: list[Point] = sorted({(p[0], p[1]) for p in points})
    if not pts:
        raise ValueError("convex_hull: need at least one point, got none")
    # One sum instead of a test per coordinate: any NaN or infinity makes it non-finite.
    # (So do finite coordinates beyond 1e307 m, which no group has.)
    if not math.isfinite(sum(map(sum, pts))):
        raise ValueError("convex_hull: coordinates must be finite")
    if len(pts) <= 2:
        return pts
    return _chain(pts)[:-1] + _chain(reversed(pts))[:-1]


def polygon_area(vertices: Sequence[Point]) -> float:
    """Signed area (shoelace), positive for counter-clockwise vertices."""
    n = len(vertices)
    acc = 0.0
    for k in range(n):
        x0, y0 = vertices[k]
        x1, y1 = vertices[(k + 1) % n]
        acc += x0 * y1 - x1 * y0
    return 0.5 * acc


def hull_center(vertices: Sequence[Point]) -> Point:
    """q_c: the mean of the hull vertices (paper Sec. IV-C, not the area centroid)."""
    n = len(vertices)
    if n == 0:
        raise ValueError("hull_center: the hull has no vertices")
    sx = sy = 0.0
    for x, y in vertices:
        sx += x
        sy += y
    return (sx / n, sy / n)


def _halfplanes(vertices: Sequence[Point]) -> list[tuple[float, float, float]]:
    """Outward half-planes (nx, ny, c) with n . x <= c inside, for a hull of 2+ vertices.

    A segment (two vertices) is the zero-width strip of its two sides closed by two end caps,
    so the same ray test serves polygons and segments.
    """
    if len(vertices) == 2:
        (ax, ay), (bx, by) = vertices
        ex, ey = bx - ax, by - ay
        nx, ny = ey, -ex
        return [
            (nx, ny, nx * ax + ny * ay),
            (-nx, -ny, -(nx * ax + ny * ay)),
            (ex, ey, ex * bx + ey * by),
            (-ex, -ey, -(ex * ax + ey * ay)),
        ]
    planes = []
    n = len(vertices)
    for k in range(n):
        ax, ay = vertices[k]
        bx, by = vertices[(k + 1) % n]
        nx, ny = by - ay, ax - bx  # outward normal of a counter-clockwise edge
        planes.append((nx, ny, nx * ax + ny * ay))
    return planes


def ray_exit(vertices: Sequence[Point], origin: Point, direction: Point) -> Point:
    """g_i: where the ray from ``origin`` along ``direction`` leaves the hull (Sec. IV-F).

    ``origin`` must lie in the hull (q_c always does). The exit point is found exactly as the
    nearest crossing of the ray with the hull's outward half-planes. For a one-vertex hull
    it is that vertex; for a segment hit off its axis it is the origin itself (the segment
    has no width there).

    Raises:
        ValueError: when ``direction`` is the zero vector (the caller picks a fallback).
    """
    if len(vertices) == 1:
        return vertices[0]
    dx, dy = direction
    if dx == 0.0 and dy == 0.0:
        raise ValueError("ray_exit: direction is the zero vector")
    ox, oy = origin
    t_exit = math.inf
    if len(vertices) == 2:
        for nx, ny, c in _halfplanes(vertices):
            rate = nx * dx + ny * dy
            if rate > 0.0:
                # Clamp at 0: an origin a rounding error outside a face exits at itself.
                t_exit = min(t_exit, max((c - (nx * ox + ny * oy)) / rate, 0.0))
    else:
        # The same test for a polygon's edges, inlined: this runs once per agent step.
        ax, ay = vertices[-1]
        for bx, by in vertices:
            nx, ny = by - ay, ax - bx  # outward normal of the counter-clockwise edge a -> b
            rate = nx * dx + ny * dy
            if rate > 0.0:
                t_exit = min(t_exit, max((nx * (ax - ox) + ny * (ay - oy)) / rate, 0.0))
            ax, ay = bx, by
    if not math.isfinite(t_exit):
        return origin
    return (ox + t_exit * dx, oy + t_exit * dy)


def _segment_distance(p: Point, a: Point, b: Point) -> float:
    ex, ey = b[0] - a[0], b[1] - a[1]
    px, py = p[0] - a[0], p[1] - a[1]
    length2 = ex * ex + ey * ey
    t = 0.0 if length2 == 0.0 else min(max((px * ex + py * ey) / length2, 0.0), 1.0)
    return math.hypot(px - t * ex, py - t * ey)


def distance_to_hull(vertices: Sequence[Point], point: Point) -> float:
    """Euclidean distance from ``point`` to the hull polygon: 0 on or inside it."""
    n = len(vertices)
    if n == 1:
        return math.hypot(point[0] - vertices[0][0], point[1] - vertices[0][1])
    if n == 2:
        return _segment_distance(point, vertices[0], vertices[1])
    inside = True
    best = math.inf
    for k in range(n):
        a = vertices[k]
        b = vertices[(k + 1) % n]
        # Strictly inside every edge: a point on an edge's line beyond a sliver's tip has a
        # cross of 0 on both long edges, and the distances to the edges say how far it is.
        if _cross(a, b, point) <= 0.0:
            inside = False
        best = min(best, _segment_distance(point, a, b))
    return 0.0 if inside else best


def segment_to_hull(vertices: Sequence[Point], a: Point, b: Point) -> float:
    """Euclidean distance from the segment ``a``-``b`` to the hull polygon: 0 when they meet.

    Two convex sets that do not meet are nearest at a vertex of one of them (an end of the
    segment, or a vertex of the hull); they meet when an end lies in the hull or the segment
    crosses one of its edges.
    """
    n = len(vertices)
    if n == 0:
        raise ValueError("segment_to_hull: the hull has no vertices")
    best = min(distance_to_hull(vertices, a), distance_to_hull(vertices, b))
    if best == 0.0:
        return 0.0
    for k, v in enumerate(vertices):
        best = min(best, _segment_distance(v, a, b))
        if n >= 2:
            w = vertices[(k + 1) % n]
            c1, c2 = _cross(a, b, v), _cross(a, b, w)
            c3, c4 = _cross(v, w, a), _cross(v, w, b)
            if c1 * c2 < 0.0 and c3 * c4 < 0.0:
                return 0.0  # the segment crosses this edge
    return best


def segment_near_hull(vertices: Sequence[Point], a: Point, b: Point, keep: float) -> bool:
    """Whether the segment ``a``-``b`` passes within ``keep`` of the hull polygon:
    ``segment_to_hull(vertices, a, b) < keep``, decided with early exits and no calls, as the
    around rule asks on every step (:mod:`fleet.control.standoff`)."""
    n = len(vertices)
    if n == 0:
        raise ValueError("segment_near_hull: the hull has no vertices")
    ax, ay = a
    ex, ey = b[0] - ax, b[1] - ay
    length2 = ex * ex + ey * ey
    keep2 = keep * keep
    # Each vertex's distance to the segment.
    for vx, vy in vertices:
        px, py = vx - ax, vy - ay
        t = 0.0 if length2 == 0.0 else min(max((px * ex + py * ey) / length2, 0.0), 1.0)
        dx, dy = px - t * ex, py - t * ey
        if dx * dx + dy * dy < keep2:
            return True
    if n == 1:
        return False
    # Each end's distance to each edge, an end inside the hull, and a crossing of an edge.
    edges = (
        ((vertices[0], vertices[1]),)
        if n == 2
        else tuple((vertices[k - 1], vertices[k]) for k in range(n))
    )
    inside_a = inside_b = n > 2
    for (ux, uy), (wx, wy) in edges:
        fx, fy = wx - ux, wy - uy
        edge2 = fx * fx + fy * fy
        for qx, qy in (a, b):
            px, py = qx - ux, qy - uy
            t = 0.0 if edge2 == 0.0 else min(max((px * fx + py * fy) / edge2, 0.0), 1.0)
            dx, dy = px - t * fx, py - t * fy
            if dx * dx + dy * dy < keep2:
                return True
        ca = fx * (ay - uy) - fy * (ax - ux)  # which side of the edge each end is on
        cb = fx * (b[1] - uy) - fy * (b[0] - ux)
        inside_a = inside_a and ca > 0.0
        inside_b = inside_b and cb > 0.0
        cu = ex * (uy - ay) - ey * (ux - ax)  # which side of the segment each edge end is on
        cw = ex * (wy - ay) - ey * (wx - ax)
        if ca * cb < 0.0 and cu * cw < 0.0:
            return True
    return inside_a or inside_b


def offset_curve(
    vertices: Sequence[Point], d: float, max_step: float = math.pi / 18
) -> list[Point]:
    """The closed curve at distance ``d`` > 0 around the hull (its Minkowski sum with a disk).

    Straight pieces parallel to each edge, joined by arcs of radius ``d`` around each vertex,
    sampled every ``max_step`` rad at most; a point gives a circle and a segment a stadium. The
    first point is repeated at the end so that the strip closes.
    """
    if not d > 0.0:
        raise ValueError(f"offset_curve: d must be > 0, got {d}")
    n = len(vertices)
    if n == 0:
        return []
    if n == 1:
        (cx, cy), steps = vertices[0], max(math.ceil(2 * math.pi / max_step), 8)
        circle = [
            (cx + d * math.cos(2 * math.pi * k / steps), cy + d * math.sin(2 * math.pi * k / steps))
            for k in range(steps)
        ]
        return [*circle, circle[0]]
    # A segment is walked there and back, a 2-gon whose two edges face away from each other.
    normals = []
    for k in range(n):
        (ax, ay), (bx, by) = vertices[k], vertices[(k + 1) % n]
        length = math.hypot(bx - ax, by - ay)
        normals.append(math.atan2(-(bx - ax) / length, (by - ay) / length))  # outward, CCW hull
    curve: list[Point] = []
    for k in range(n):
        vx, vy = vertices[k]
        start = normals[k - 1]
        sweep = (normals[k] - start) % (2 * math.pi)  # counter-clockwise from edge k-1 to edge k
        steps = max(math.ceil(sweep / max_step), 1)
        for j in range(steps + 1):
            a = start + sweep * j / steps
            curve.append((vx + d * math.cos(a), vy + d * math.sin(a)))
    curve.append(curve[0])
    return curve


def grown_exit(vertices: Sequence[Point], origin: Point, direction: Point, d: float) -> Point:
    """Where the ray from ``origin`` along ``direction`` leaves the hull grown by ``d`` > 0.

    The hull grown by d (its Minkowski sum with a disk of radius d) is every point within d of
    the hull polygon: a circle for one vertex, a stadium for a segment. ``origin`` must lie in
    the hull (q_c always does), so the exit is the one point of the ray at distance exactly d
    from the hull: the goal of ``method = "clearance"``.

    Exact, in closed form: the grown hull is the union of each edge's stadium, so the ray
    leaves it at the largest parameter at which it leaves any of them. That point lies either
    on an edge pushed out by d (where it projects inside the edge) or on the circle of radius
    d around a vertex (the larger root of a quadratic); every such crossing is a point of the
    grown hull, so the largest one is the exit.

    Raises:
        ValueError: when ``direction`` is the zero vector or ``d`` is not > 0.
    """
    if not d > 0.0:
        raise ValueError(f"grown_exit: d must be > 0, got {d}")
    dx, dy = direction
    scale = max(abs(dx), abs(dy))
    if scale == 0.0:
        raise ValueError("grown_exit: direction is the zero vector")
    # Only the direction matters: scaled to a largest component of 1, a direction as short as
    # 1e-286 (a robot a rounding error from q_c) does not underflow when squared.
    dx, dy = dx / scale, dy / scale
    norm2 = dx * dx + dy * dy
    ox, oy = origin
    best = 0.0
    for vx, vy in vertices:  # circles of radius d around the vertices
        fx, fy = ox - vx, oy - vy
        half_b = fx * dx + fy * dy
        disc = half_b * half_b - norm2 * (fx * fx + fy * fy - d * d)
        if disc >= 0.0:
            best = max(best, (-half_b + math.sqrt(disc)) / norm2)
    n = len(vertices)
    if n >= 2:
        # Edges pushed out by d; a segment is the 2-gon a -> b -> a, one edge per side.
        edges = [(vertices[0], vertices[1]), (vertices[1], vertices[0])] if n == 2 else None
        for a, b in edges or ((vertices[k - 1], vertices[k]) for k in range(n)):
            (ax, ay), (bx, by) = a, b
            ex, ey = bx - ax, by - ay
            length = math.hypot(ex, ey)
            nx, ny = ey / length, -ex / length  # outward unit normal of a CCW edge a -> b
            rate = nx * dx + ny * dy
            if rate <= 0.0:
                continue
            t = (nx * (ax - ox) + ny * (ay - oy) + d) / rate
            px, py = ox + t * dx - ax, oy + t * dy - ay
            along = px * ex + py * ey
            if 0.0 <= along <= length * length:
                best = max(best, t)
    return (ox + best * dx, oy + best * dy)

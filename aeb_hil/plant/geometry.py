"""Planar geometry of the intersection plant: poses, vehicle rectangles, intersections, frames.

Conventions (fixed for the whole plant):

* Global frame: metres, ENU-like, headings counter-clockwise positive from +x.
* A :class:`Pose` is the geometric centre of a vehicle rectangle plus its heading and its
  length/width.
* Ego frame (radar outputs): origin at the ego FRONT-BUMPER CENTRE, x forward, y left.

Everything here is pure-Python float arithmetic on tuples: these functions run at the plant
and sensor cycle rates in sweeps of a thousand runs, where numpy's per-call overhead would
dominate for 2-D vectors.

Touching counts as intersecting (closed sets) in :func:`segments_intersect`,
:func:`segment_intersects_polygon` and :func:`rectangles_overlap`, so "the rectangles touch" is a
collision. :func:`segment_penetration_m` is the opposite: it only measures the part of a
segment strictly inside a polygon, so a line of sight that grazes a building corner is clear.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Vec2 = tuple[float, float]
"""A point or a vector in the plane, (x, y) in metres (or m/s for velocities)."""

Polygon = tuple[Vec2, ...]
"""A convex polygon, vertices in counter-clockwise order."""

EPS_M = 1e-9
"""Geometric tolerance in metres (far below any physical size in the plant)."""

DEFAULT_VEHICLE_LENGTH_M = (
    4.4  # brief: both vehicles 4.4 m x 1.8 m (compact car, e.g. VW Golf class)
)
DEFAULT_VEHICLE_WIDTH_M = 1.8


@dataclass(frozen=True, slots=True)
class Pose:
    """Geometric centre, heading and footprint of a vehicle rectangle (global frame)."""

    x_m: float
    y_m: float
    heading_rad: float
    length_m: float = DEFAULT_VEHICLE_LENGTH_M
    width_m: float = DEFAULT_VEHICLE_WIDTH_M

    def __post_init__(self) -> None:
        for name in ("x_m", "y_m", "heading_rad"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)!r}")
        for name in ("length_m", "width_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be positive and finite, got {value!r}")


# --------------------------------------------------------------------------------------------
# Small vector helpers
# --------------------------------------------------------------------------------------------


def wrap_angle(angle_rad: float) -> float:
    """Wrap an angle into [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def front_center(pose: Pose) -> Vec2:
    """Centre of the front bumper (origin of the ego frame) in the global frame."""
    half = 0.5 * pose.length_m
    return (
        pose.x_m + half * math.cos(pose.heading_rad),
        pose.y_m + half * math.sin(pose.heading_rad),
    )


def rectangle_corners(pose: Pose) -> tuple[Vec2, Vec2, Vec2, Vec2]:
    """Corners of the vehicle rectangle, counter-clockwise: front-left, rear-left, rear-right,
    front-right.

    Edge ``i`` runs from corner ``i`` to corner ``i + 1``: left side, rear, right side, front.
    """
    c = math.cos(pose.heading_rad)
    s = math.sin(pose.heading_rad)
    hl = 0.5 * pose.length_m
    hw = 0.5 * pose.width_m
    lx, ly = hl * c, hl * s  # half-length along the heading
    wx, wy = -hw * s, hw * c  # half-width to the left
    x, y = pose.x_m, pose.y_m
    return (
        (x + lx + wx, y + ly + wy),
        (x - lx + wx, y - ly + wy),
        (x - lx - wx, y - ly - wy),
        (x + lx - wx, y + ly - wy),
    )


def closest_point_on_segment(point: Vec2, a: Vec2, b: Vec2) -> tuple[Vec2, float]:
    """Closest point to ``point`` on segment ``a``-``b`` and its parameter t in [0, 1]."""
    ex, ey = b[0] - a[0], b[1] - a[1]
    len2 = ex * ex + ey * ey
    if len2 <= 0.0:
        return a, 0.0
    t = ((point[0] - a[0]) * ex + (point[1] - a[1]) * ey) / len2
    t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
    return (a[0] + t * ex, a[1] + t * ey), t


def point_segment_distance_m(point: Vec2, a: Vec2, b: Vec2) -> float:
    """Euclidean distance from ``point`` to segment ``a``-``b``."""
    q, _ = closest_point_on_segment(point, a, b)
    return math.hypot(point[0] - q[0], point[1] - q[1])


# --------------------------------------------------------------------------------------------
# Frames
# --------------------------------------------------------------------------------------------


def rotate_global_to_ego(vector: Vec2, heading_rad: float) -> Vec2:
    """Express a global-frame vector (e.g. a velocity) in a frame rotated by ``heading_rad``."""
    c = math.cos(heading_rad)
    s = math.sin(heading_rad)
    return (c * vector[0] + s * vector[1], -s * vector[0] + c * vector[1])


def rotate_ego_to_global(vector: Vec2, heading_rad: float) -> Vec2:
    """Inverse of :func:`rotate_global_to_ego`."""
    c = math.cos(heading_rad)
    s = math.sin(heading_rad)
    return (c * vector[0] - s * vector[1], s * vector[0] + c * vector[1])


def global_to_ego(point: Vec2, ego: Pose) -> Vec2:
    """Global point -> ego frame (origin front-bumper centre, x forward, y left)."""
    fx, fy = front_center(ego)
    return rotate_global_to_ego((point[0] - fx, point[1] - fy), ego.heading_rad)


def ego_to_global(point: Vec2, ego: Pose) -> Vec2:
    """Ego-frame point (origin front-bumper centre) -> global frame."""
    fx, fy = front_center(ego)
    dx, dy = rotate_ego_to_global(point, ego.heading_rad)
    return (fx + dx, fy + dy)


# --------------------------------------------------------------------------------------------
# Segments
# --------------------------------------------------------------------------------------------


def _cross(o: Vec2, a: Vec2, b: Vec2) -> float:
    """z of (a - o) x (b - o): > 0 when o -> a -> b turns counter-clockwise."""
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _side(p: Vec2, q: Vec2, r: Vec2, tol_m: float) -> int:
    """Side of point r relative to the directed line p->q: +1 left, -1 right, 0 on it (within
    ``tol_m``). A degenerate p == q reports 0 only when r coincides with p."""
    length = math.hypot(q[0] - p[0], q[1] - p[1])
    if length <= tol_m:
        return 0 if math.hypot(r[0] - p[0], r[1] - p[1]) <= tol_m else 1
    d = _cross(p, q, r) / length  # signed distance of r from the line
    if d > tol_m:
        return 1
    if d < -tol_m:
        return -1
    return 0


def _on_segment(p: Vec2, q: Vec2, r: Vec2, tol_m: float) -> bool:
    """r (known to be collinear with p-q) lies within the segment's bounding box."""
    return (
        min(p[0], q[0]) - tol_m <= r[0] <= max(p[0], q[0]) + tol_m
        and min(p[1], q[1]) - tol_m <= r[1] <= max(p[1], q[1]) + tol_m
    )


def segments_intersect(p1: Vec2, p2: Vec2, q1: Vec2, q2: Vec2, tol_m: float = EPS_M) -> bool:
    """Closed segments p1-p2 and q1-q2 share at least one point (touching counts).

    Robust for parallel and collinear segments and for degenerate (point) segments.
    """
    d1 = _side(q1, q2, p1, tol_m)
    d2 = _side(q1, q2, p2, tol_m)
    d3 = _side(p1, p2, q1, tol_m)
    d4 = _side(p1, p2, q2, tol_m)
    if d1 * d2 < 0 and d3 * d4 < 0:
        return True
    if d1 == 0 and _on_segment(q1, q2, p1, tol_m):
        return True
    if d2 == 0 and _on_segment(q1, q2, p2, tol_m):
        return True
    if d3 == 0 and _on_segment(p1, p2, q1, tol_m):
        return True
    return d4 == 0 and _on_segment(p1, p2, q2, tol_m)


def segment_intersection_point(
    p1: Vec2, p2: Vec2, q1: Vec2, q2: Vec2, tol_m: float = EPS_M
) -> Vec2 | None:
    """First point of segment p1-p2 (walking from p1) that also lies on q1-q2, or None.

    For crossing segments this is the unique crossing point; for collinear overlapping
    segments it is the start of the overlap nearest to p1.
    """
    if not segments_intersect(p1, p2, q1, q2, tol_m):
        return None
    rx, ry = p2[0] - p1[0], p2[1] - p1[1]
    sx, sy = q2[0] - q1[0], q2[1] - q1[1]
    denom = rx * sy - ry * sx
    r_len = math.hypot(rx, ry)
    s_len = math.hypot(sx, sy)
    if r_len > tol_m and s_len > tol_m and abs(denom) > 1e-12 * r_len * s_len:
        t = ((q1[0] - p1[0]) * sy - (q1[1] - p1[1]) * sx) / denom
        t = min(max(t, 0.0), 1.0)
        return (p1[0] + t * rx, p1[1] + t * ry)
    # Parallel / collinear / degenerate: the overlap starts at p1 or at a q endpoint.
    if r_len <= tol_m:
        return p1
    candidates = [p1, q1, q2]
    best: Vec2 | None = None
    best_t = math.inf
    for c in candidates:
        if (
            point_segment_distance_m(c, p1, p2) <= tol_m
            and point_segment_distance_m(c, q1, q2) <= tol_m
        ):
            t = ((c[0] - p1[0]) * rx + (c[1] - p1[1]) * ry) / (r_len * r_len)
            if t < best_t:
                best_t = t
                best = c
    return best


def _line_segment_param(origin: Vec2, direction: Vec2, a: Vec2, b: Vec2) -> float | None:
    """Parameter t in [0, 1] where the infinite line origin + s*direction crosses segment a-b,
    or None if parallel or outside the segment."""
    ex, ey = b[0] - a[0], b[1] - a[1]
    dx, dy = direction
    denom = ex * dy - ey * dx  # e x d
    if abs(denom) < 1e-15:
        return None
    # origin + s*d = a + t*e  ->  cross with d:  t = ((origin - a) x d) / (e x d)
    t = ((origin[0] - a[0]) * dy - (origin[1] - a[1]) * dx) / denom
    if 0.0 <= t <= 1.0:
        return t
    return None


# --------------------------------------------------------------------------------------------
# Polygons and rectangles
# --------------------------------------------------------------------------------------------


def point_in_polygon(point: Vec2, polygon: Polygon, tol_m: float = EPS_M) -> bool:
    """Point inside or on the boundary (within ``tol_m``) of a convex CCW polygon."""
    n = len(polygon)
    for i in range(n):
        a = polygon[i]
        b = polygon[(i + 1) % n]
        length = math.hypot(b[0] - a[0], b[1] - a[1])
        if length <= 0.0:
            continue
        if _cross(a, b, point) / length < -tol_m:
            return False
    return True


def segment_intersects_polygon(p: Vec2, q: Vec2, polygon: Polygon, tol_m: float = EPS_M) -> bool:
    """Closed segment p-q touches or enters the closed convex polygon."""
    if point_in_polygon(p, polygon, tol_m) or point_in_polygon(q, polygon, tol_m):
        return True
    n = len(polygon)
    return any(segments_intersect(p, q, polygon[i], polygon[(i + 1) % n], tol_m) for i in range(n))


def segment_intersects_rectangle(p: Vec2, q: Vec2, pose: Pose, tol_m: float = EPS_M) -> bool:
    """Closed segment p-q touches or enters the vehicle rectangle of ``pose``."""
    return segment_intersects_polygon(p, q, rectangle_corners(pose), tol_m)


def segment_penetration_m(p: Vec2, q: Vec2, polygon: Polygon) -> float:
    """Length of the part of segment p-q strictly inside a convex CCW polygon (Cyrus-Beck).

    Zero when the segment misses the polygon, only touches a vertex, or runs along an edge.
    This is the occlusion primitive: a line of sight is blocked when it is > ``EPS_M``.
    """
    dx, dy = q[0] - p[0], q[1] - p[1]
    t0, t1 = 0.0, 1.0
    n = len(polygon)
    for i in range(n):
        a = polygon[i]
        b = polygon[(i + 1) % n]
        # outward normal of a CCW edge (ex, ey) is (ey, -ex); inside: f(t) = num + den*t < 0
        nx, ny = b[1] - a[1], a[0] - b[0]
        num = nx * (p[0] - a[0]) + ny * (p[1] - a[1])
        den = nx * dx + ny * dy
        if den == 0.0:
            if num >= 0.0:  # parallel and outside, or running along the edge line
                return 0.0
            continue
        t = -num / den
        if den < 0.0:
            if t > t0:
                t0 = t
        elif t < t1:
            t1 = t
        if t0 >= t1:
            return 0.0
    return (t1 - t0) * math.hypot(dx, dy)


def _projection_radius(pose: Pose, ux: float, uy: float) -> float:
    """Half-extent of the rectangle of ``pose`` projected on unit axis (ux, uy)."""
    c = math.cos(pose.heading_rad)
    s = math.sin(pose.heading_rad)
    return 0.5 * pose.length_m * abs(c * ux + s * uy) + 0.5 * pose.width_m * abs(-s * ux + c * uy)


def rectangles_overlap(a: Pose, b: Pose, tol_m: float = EPS_M) -> bool:
    """Separating axis theorem for two oriented rectangles; touching (a gap up to ``tol_m``,
    which absorbs floating-point round-off) counts as overlap."""
    dx = b.x_m - a.x_m
    dy = b.y_m - a.y_m
    for heading in (a.heading_rad, b.heading_rad):
        c = math.cos(heading)
        s = math.sin(heading)
        for ux, uy in ((c, s), (-s, c)):
            gap = (
                abs(dx * ux + dy * uy)
                - _projection_radius(a, ux, uy)
                - _projection_radius(b, ux, uy)
            )
            if gap > tol_m:
                return False
    return True


def rectangle_gap_m(a: Pose, b: Pose) -> float:
    """Minimum distance between two vehicle rectangles; 0.0 when they touch or overlap."""
    if rectangles_overlap(a, b):
        return 0.0
    ca = rectangle_corners(a)
    cb = rectangle_corners(b)
    best = math.inf
    for pts, other in ((ca, cb), (cb, ca)):
        for p in pts:
            for i in range(4):
                d = point_segment_distance_m(p, other[i], other[(i + 1) % 4])
                if d < best:
                    best = d
    return best

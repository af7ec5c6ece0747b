"""Unit tests of plant.geometry: rectangles, segment tests, SAT overlap, frames."""

from __future__ import annotations

import math

import pytest

from aeb_hil.plant.geometry import (
    Pose,
    closest_point_on_segment,
    ego_to_global,
    front_center,
    global_to_ego,
    point_in_polygon,
    rectangle_corners,
    rectangle_gap_m,
    rectangles_overlap,
    rotate_ego_to_global,
    rotate_global_to_ego,
    segment_intersection_point,
    segment_intersects_rectangle,
    segment_penetration_m,
    segments_intersect,
    wrap_angle,
)

SQUARE = ((0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0))  # CCW


def test_pose_validation_names_field() -> None:
    with pytest.raises(ValueError, match="length_m"):
        Pose(0.0, 0.0, 0.0, length_m=0.0)
    with pytest.raises(ValueError, match="width_m"):
        Pose(0.0, 0.0, 0.0, width_m=-1.0)
    with pytest.raises(ValueError, match="x_m"):
        Pose(math.nan, 0.0, 0.0)


def test_rectangle_corners_heading_zero_and_ccw() -> None:
    fl, rl, rr, fr = rectangle_corners(Pose(1.0, 2.0, 0.0, 4.4, 1.8))
    assert fl == pytest.approx((3.2, 2.9))
    assert rl == pytest.approx((-1.2, 2.9))
    assert rr == pytest.approx((-1.2, 1.1))
    assert fr == pytest.approx((3.2, 1.1))
    corners = rectangle_corners(Pose(0.0, 0.0, 0.7))
    area2 = sum(
        corners[i][0] * corners[(i + 1) % 4][1] - corners[(i + 1) % 4][0] * corners[i][1]
        for i in range(4)
    )
    assert area2 / 2.0 == pytest.approx(4.4 * 1.8)  # positive => counter-clockwise


def test_rectangle_corners_heading_90() -> None:
    fl, _, rr, _ = rectangle_corners(Pose(0.0, 0.0, math.pi / 2, 4.4, 1.8))
    assert fl == pytest.approx((-0.9, 2.2))
    assert rr == pytest.approx((0.9, -2.2))


@pytest.mark.parametrize(
    ("p1", "p2", "q1", "q2", "expected"),
    [
        ((0, 0), (2, 2), (0, 2), (2, 0), True),  # proper crossing
        ((0, 0), (1, 0), (2, 0), (3, 0), False),  # collinear, disjoint
        ((0, 0), (2, 0), (1, 0), (3, 0), True),  # collinear, overlapping
        ((0, 0), (1, 0), (1, 0), (2, 0), True),  # collinear, touching at an end
        ((0, 0), (2, 0), (0, 1), (2, 1), False),  # parallel, apart
        ((0, 0), (2, 0), (1, 0), (1, 5), True),  # T-junction touch
        ((0, 0), (2, 0), (1, 1e-6), (1, 5), False),  # just above
        ((0, 0), (0, 0), (0, 0), (1, 1), True),  # degenerate point on segment
        ((0.5, 0.6), (0.5, 0.6), (0, 0), (1, 1), False),  # degenerate point off segment
        ((0, 0), (1, 1), (2, 2), (3, 3), False),  # collinear diagonal, disjoint
    ],
)
def test_segments_intersect_table(
    p1: tuple[float, float],
    p2: tuple[float, float],
    q1: tuple[float, float],
    q2: tuple[float, float],
    expected: bool,
) -> None:
    assert segments_intersect(p1, p2, q1, q2) is expected
    assert segments_intersect(q1, q2, p1, p2) is expected  # symmetric


def test_segment_intersection_point() -> None:
    assert segment_intersection_point((0, 0), (2, 2), (0, 2), (2, 0)) == pytest.approx((1.0, 1.0))
    assert segment_intersection_point((0, 0), (1, 0), (0, 1), (1, 1)) is None
    # collinear overlap: the first shared point walking from p1
    assert segment_intersection_point((0, 0), (4, 0), (1, 0), (3, 0)) == pytest.approx((1.0, 0.0))
    assert segment_intersection_point((2, 0), (4, 0), (1, 0), (3, 0)) == pytest.approx((2.0, 0.0))


@pytest.mark.parametrize(
    ("p", "q", "expected"),
    [
        ((-1.0, 1.0), (3.0, 1.0), 2.0),  # straight through
        ((-1.0, -1.0), (3.0, 3.0), 2.0 * math.sqrt(2.0)),  # diagonal corner to corner
        ((-1.0, 1.0), (1.0, 1.0), 1.0),  # ends inside
        ((0.5, 0.5), (1.5, 1.5), math.sqrt(2.0)),  # wholly inside
        ((-1.0, 3.0), (3.0, -1.0), 2.0 * math.sqrt(2.0)),  # anti-diagonal (0, 2)-(2, 0)
        ((-1.0, 1.0), (1.0, 3.0), 0.0),  # touches the vertex (0, 2) only
        ((0.0, -1.0), (0.0, 3.0), 0.0),  # runs along the left edge
        ((-1.0, 5.0), (5.0, 5.0), 0.0),  # misses
    ],
)
def test_segment_penetration(
    p: tuple[float, float], q: tuple[float, float], expected: float
) -> None:
    assert segment_penetration_m(p, q, SQUARE) == pytest.approx(expected, abs=1e-12)


def test_point_in_polygon_boundary_counts() -> None:
    assert point_in_polygon((1.0, 1.0), SQUARE)
    assert point_in_polygon((2.0, 1.0), SQUARE)
    assert not point_in_polygon((2.1, 1.0), SQUARE)


@pytest.mark.parametrize(
    ("p", "q", "expected"),
    [
        ((-5.0, 0.0), (5.0, 0.0), True),  # through the middle
        ((-5.0, 0.9), (5.0, 0.9), True),  # along the left side (touching)
        ((-5.0, 0.91), (5.0, 0.91), False),  # just beside it
        ((0.0, 0.0), (0.1, 0.1), True),  # wholly inside
        ((2.2, 5.0), (2.2, -5.0), True),  # along the front
        ((3.0, 0.0), (2.21, 0.0), False),  # stops short of the front
    ],
)
def test_segment_intersects_rectangle(
    p: tuple[float, float], q: tuple[float, float], expected: bool
) -> None:
    assert segment_intersects_rectangle(p, q, Pose(0.0, 0.0, 0.0)) is expected


@pytest.mark.parametrize(
    ("b", "expected"),
    [
        (Pose(4.4, 0.0, 0.0), True),  # nose to tail, touching
        (Pose(4.4 + 1e-6, 0.0, 0.0), False),  # 1 um apart
        (Pose(0.0, 1.8, 0.0), True),  # side by side, touching
        (Pose(0.0, 1.81, 0.0), False),
        (Pose(2.2 + 0.9, 0.0, math.pi / 2), True),  # T-bone, touching
        (Pose(2.2 + 0.9 + 0.01, 0.0, math.pi / 2), False),
        (Pose(3.5, 3.5, math.pi / 4), False),  # diagonal neighbour, separated
        (Pose(3.0, 3.0, math.pi / 4), True),  # its rear-right corner (2.08, 0.81) is inside
        (Pose(1.0, 0.5, 0.3), True),  # overlapping
    ],
)
def test_rectangles_overlap_sat(b: Pose, expected: bool) -> None:
    a = Pose(0.0, 0.0, 0.0)
    assert rectangles_overlap(a, b) is expected
    assert rectangles_overlap(b, a) is expected


def test_sat_needs_rotated_axes() -> None:
    # A 45-deg "diamond" beside the corner of an axis-aligned square: their bounding boxes
    # overlap, only the diamond's own edge normal separates them.
    cx, cy = 2.314, 2.0
    a = Pose(0.0, 0.0, 0.0, 2.0, 2.0)
    b = Pose(cx, cy, math.pi / 4, 2.0, 2.0)
    assert cx - math.sqrt(2.0) < 1.0 and cy - math.sqrt(2.0) < 1.0  # bounding boxes overlap
    assert not rectangles_overlap(a, b)
    # closest approach: corner (1, 1) of a to the diamond edge x + y = cx + cy - sqrt(2)
    expected = (cx + cy - math.sqrt(2.0) - 2.0) / math.sqrt(2.0)
    assert rectangle_gap_m(a, b) == pytest.approx(expected, abs=1e-9)
    assert rectangles_overlap(a, Pose(cx - 0.7, cy - 0.7, math.pi / 4, 2.0, 2.0))


def test_rectangle_gap() -> None:
    a = Pose(0.0, 0.0, 0.0)
    assert rectangle_gap_m(a, Pose(10.0, 0.0, 0.0)) == pytest.approx(10.0 - 4.4)
    assert rectangle_gap_m(a, Pose(0.0, 5.0, math.pi / 2)) == pytest.approx(5.0 - 0.9 - 2.2)
    assert rectangle_gap_m(a, Pose(1.0, 0.0, 0.0)) == 0.0


def test_closest_point_on_segment_clamps() -> None:
    assert closest_point_on_segment((5.0, 1.0), (0.0, 0.0), (2.0, 0.0)) == ((2.0, 0.0), 1.0)
    q, t = closest_point_on_segment((1.0, 1.0), (0.0, 0.0), (2.0, 0.0))
    assert q == pytest.approx((1.0, 0.0))
    assert t == pytest.approx(0.5)


def test_frames_round_trip_and_origin() -> None:
    ego = Pose(-20.0, 3.0, 0.4, 4.4, 1.8)
    assert global_to_ego(front_center(ego), ego) == pytest.approx((0.0, 0.0), abs=1e-12)
    centre = global_to_ego((ego.x_m, ego.y_m), ego)
    assert centre == pytest.approx((-2.2, 0.0), abs=1e-12)
    for p in [(0.0, 0.0), (5.0, -7.0), (-30.0, 12.5)]:
        assert ego_to_global(global_to_ego(p, ego), ego) == pytest.approx(p, abs=1e-9)


def test_frame_axes_forward_left() -> None:
    ego = Pose(0.0, 0.0, math.pi / 2)  # facing +y: its left is -x
    dx, dy = global_to_ego((-1.0, 2.2 + 5.0), ego)
    assert dx == pytest.approx(5.0)
    assert dy == pytest.approx(1.0)
    assert rotate_global_to_ego((0.0, 3.0), math.pi / 2) == pytest.approx((3.0, 0.0))
    assert rotate_ego_to_global((3.0, 0.0), math.pi / 2) == pytest.approx((0.0, 3.0))


@pytest.mark.parametrize("angle", [0.0, math.pi, -math.pi, 3 * math.pi, 7.0, -7.0])
def test_wrap_angle(angle: float) -> None:
    w = wrap_angle(angle)
    assert -math.pi <= w < math.pi
    assert math.cos(w) == pytest.approx(math.cos(angle))
    assert math.sin(w) == pytest.approx(math.sin(angle), abs=1e-12)

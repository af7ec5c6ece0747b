"""Unit tests of plant.world: scenario validation, collision course, building, clearance."""

from __future__ import annotations

import dataclasses
import math

import pytest

from aeb_hil.plant.geometry import (
    Pose,
    front_center,
    point_in_polygon,
    rectangle_gap_m,
    rectangles_overlap,
)
from aeb_hil.plant.world import (
    DEFAULT_BUILDING_CORNER_X_M,
    DEFAULT_BUILDING_CORNER_Y_M,
    Field,
    IntersectionParams,
    ScenarioParams,
    collided,
    constant_speed_poses,
    ego_cleared,
    ego_front_distances,
    initial_poses,
    initial_velocities,
    line_of_sight,
    target_cleared,
)

KMH = 1.0 / 3.6
PAPER_SPEEDS_KMH = (5.0, 10.0, 20.0, 30.0, 45.0, 60.0)  # the paper's 5-60 km/h result grid


# ---------------------------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("changes", "field_name"),
    [
        ({"ego_speed_mps": 0.0}, "ego_speed_mps"),
        ({"ego_speed_mps": -1.0}, "ego_speed_mps"),
        ({"ego_speed_mps": 200.01 * KMH}, "ego_speed_mps"),
        ({"ego_speed_mps": math.nan}, "ego_speed_mps"),
        ({"target_speed_mps": 0.0}, "target_speed_mps"),
        ({"target_speed_mps": 201.0 * KMH}, "target_speed_mps"),
        ({"lead_time_s": 3.999}, "lead_time_s"),
        ({"lead_time_s": math.inf}, "lead_time_s"),
        ({"crossing_angle_rad": 0.0}, "crossing_angle_rad"),
        ({"crossing_angle_rad": math.pi}, "crossing_angle_rad"),
        ({"crossing_angle_rad": -math.pi / 2}, "crossing_angle_rad"),  # target from the left
        ({"crossing_angle_rad": math.radians(29.9)}, "crossing_angle_rad"),
        ({"field": "bogus"}, "field"),
        ({"building_corner_x_m": 1.0, "field": "obstructed"}, "building_corner_x_m"),
        ({"building_corner_y_m": -0.5, "field": "obstructed"}, "building_corner_y_m"),
        ({"building_corner_x_m": -0.5, "field": "obstructed"}, "building_corner_x_m"),
        ({"ego_width_m": 0.0}, "ego_width_m"),
        ({"target_length_m": -4.4}, "target_length_m"),
        # a target this slow would start inside the ego's path: not a proper collision course
        ({"target_speed_mps": 0.2}, "target_speed_mps"),
    ],
)
def test_invalid_scenarios_name_the_field(changes: dict[str, object], field_name: str) -> None:
    base: dict[str, object] = {"ego_speed_mps": 30 * KMH, "target_speed_mps": 30 * KMH}
    base.update(changes)
    with pytest.raises(ValueError, match=field_name):
        ScenarioParams(**base)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "changes",
    [
        {"ego_speed_mps": 200.0 * KMH},
        {"target_speed_mps": 200.0 * KMH},
        {"lead_time_s": 4.0},
        {"crossing_angle_rad": math.radians(30.0)},
        {"crossing_angle_rad": math.radians(150.0)},
        {"field": "obstructed"},
        {"field": Field.OPEN},
        {"ego_speed_mps": 1.0 * KMH},  # slow ego is fine: it starts 1.4 m before the path
    ],
)
def test_valid_boundaries_accepted(changes: dict[str, object]) -> None:
    base: dict[str, object] = {"ego_speed_mps": 30 * KMH, "target_speed_mps": 30 * KMH}
    base.update(changes)
    s = ScenarioParams(**base)  # type: ignore[arg-type]
    assert isinstance(s.field, Field)
    assert s.intersection.field is s.field


def test_string_field_is_converted_and_replace_recomputes() -> None:
    s = ScenarioParams(ego_speed_mps=10.0, target_speed_mps=10.0, field="obstructed")  # type: ignore[arg-type]
    assert s.field is Field.OBSTRUCTED
    assert len(s.intersection.obstacles) == 1
    s2 = dataclasses.replace(s, field=Field.OPEN)
    assert s2.intersection.obstacles == ()
    with pytest.raises(ValueError, match="ego_speed_mps"):
        dataclasses.replace(s, ego_speed_mps=-3.0)


# ---------------------------------------------------------------------------------------------
# Initial poses: centre-of-side collision course, lead time
# ---------------------------------------------------------------------------------------------


def test_initial_poses_90_deg_exact_numbers() -> None:
    s = ScenarioParams(ego_speed_mps=10.0, target_speed_mps=8.0, lead_time_s=5.0)
    ego, target = initial_poses(s)
    # ego front at x = -W_t/2 - v_e T = -0.9 - 50; centre 2.2 m behind
    assert ego.x_m == pytest.approx(-0.9 - 50.0 - 2.2)
    assert ego.y_m == 0.0
    assert ego.heading_rad == 0.0
    # target centre at y = 0 at impact, so it starts v_t T = 40 m before it
    assert target.x_m == pytest.approx(0.0, abs=1e-12)
    assert target.y_m == pytest.approx(-40.0)
    assert target.heading_rad == pytest.approx(math.pi / 2)
    (vex, vey), (vtx, vty) = initial_velocities(s)
    assert (vex, vey) == (10.0, 0.0)
    assert vtx == pytest.approx(0.0, abs=1e-12)
    assert vty == pytest.approx(8.0)


@pytest.mark.parametrize("ego_kmh", PAPER_SPEEDS_KMH)
@pytest.mark.parametrize("target_kmh", PAPER_SPEEDS_KMH)
def test_constant_speed_run_hits_centre_of_side_at_lead_time(
    ego_kmh: float, target_kmh: float
) -> None:
    s = ScenarioParams(ego_speed_mps=ego_kmh * KMH, target_speed_mps=target_kmh * KMH)
    t_impact = s.lead_time_s
    # no contact anywhere before the impact instant (10 ms steps)
    for k in range(int(t_impact / 0.01) - 1):
        ego, target = constant_speed_poses(s, k * 0.01)
        assert not collided(ego, target), f"early contact at t={k * 0.01:.2f} s"
    ego, target = constant_speed_poses(s, t_impact - 1e-3)
    assert not collided(ego, target)
    ego, target = constant_speed_poses(s, t_impact)
    assert collided(ego, target)
    assert rectangle_gap_m(ego, target) == 0.0
    # centre-of-side: ego front centre is the middle of the target's left side
    fx, fy = front_center(ego)
    assert fx == pytest.approx(-0.5 * s.target_width_m)
    assert fy == pytest.approx(0.0)
    assert target.y_m == pytest.approx(0.0, abs=1e-9)
    ego, target = constant_speed_poses(s, t_impact + 1e-3)
    assert collided(ego, target)


@pytest.mark.parametrize("angle_deg", [30.0, 45.0, 60.0, 75.0, 105.0, 120.0, 135.0, 150.0])
def test_oblique_crossings_are_collision_courses(angle_deg: float) -> None:
    s = ScenarioParams(
        ego_speed_mps=40 * KMH,
        target_speed_mps=35 * KMH,
        crossing_angle_rad=math.radians(angle_deg),
    )
    ego0, target0 = initial_poses(s)
    assert not collided(ego0, target0)
    ego, target = constant_speed_poses(s, s.lead_time_s)
    assert collided(ego, target)
    # the ego front centre lies on the target's left side at its middle
    th = s.crossing_angle_rad
    side_mid = (target.x_m - 0.9 * math.sin(th), target.y_m + 0.9 * math.cos(th))
    assert front_center(ego) == pytest.approx(side_mid, abs=1e-9)
    # first contact may be slightly earlier (a bumper corner), but not by much
    ego, target = constant_speed_poses(s, s.lead_time_s - 0.5)
    assert not collided(ego, target)


@pytest.mark.parametrize("lead_time_s", [4.0, 5.0, 7.5])
@pytest.mark.parametrize("ego_kmh", [5.0, 30.0, 60.0, 150.0])
def test_lead_time_respected(lead_time_s: float, ego_kmh: float) -> None:
    s = ScenarioParams(
        ego_speed_mps=ego_kmh * KMH, target_speed_mps=40 * KMH, lead_time_s=lead_time_s
    )
    ego, _ = initial_poses(s)
    d = ego_front_distances(ego, s)
    # the ego front needs exactly lead_time_s at its speed to reach the target's path edge
    assert d.to_target_path_edge_m / s.ego_speed_mps == pytest.approx(lead_time_s)
    assert d.to_conflict_point_m == pytest.approx(d.to_target_path_edge_m + 0.9)


def test_ego_front_distances_sign_and_oblique() -> None:
    s = ScenarioParams(
        ego_speed_mps=10.0, target_speed_mps=10.0, crossing_angle_rad=math.radians(60)
    )
    ego = Pose(-12.2, 0.0, 0.0)  # front at x = -10
    d = ego_front_distances(ego, s)
    assert d.to_conflict_point_m == pytest.approx(10.0)
    # near edge of the 60-deg target band crosses y = 0 at x = -0.9 / sin(60 deg)
    assert d.to_target_path_edge_m == pytest.approx(10.0 - 0.9 / math.sin(math.radians(60)))
    past = ego_front_distances(Pose(3.0 - 2.2, 0.0, 0.0), s)  # front at x = +3
    assert past.to_conflict_point_m == pytest.approx(-3.0)
    assert past.to_target_path_edge_m < 0.0


# ---------------------------------------------------------------------------------------------
# Collision and clearance
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("target", "expected"),
    [
        (Pose(0.0, 0.0, math.pi / 2), True),  # ego front touching the middle of its side
        (Pose(0.01, 0.0, math.pi / 2), False),
        (Pose(0.0, -3.09, math.pi / 2), True),  # target front corner grazing ego front corner
        (Pose(0.0, -3.11, math.pi / 2), False),
    ],
)
def test_collided_table(target: Pose, expected: bool) -> None:
    ego = Pose(-0.9 - 2.2, 0.0, 0.0)  # front at x = -0.9
    assert collided(ego, target) is expected
    assert collided(ego, target) is rectangles_overlap(target, ego)


@pytest.mark.parametrize(
    ("target_y", "margin", "expected"),
    [
        (-30.0, 0.0, False),  # still approaching
        (0.0, 0.0, False),  # in the ego lane
        (0.9 + 2.2, 0.0, False),  # rear exactly on the ego's left edge line: not yet
        (0.9 + 2.2 + 0.01, 0.0, True),  # rear 1 cm beyond the ego's swept path
        (0.9 + 2.2 + 0.01, 0.5, False),  # ...but not beyond a 0.5 m margin
        (0.9 + 2.2 + 0.51, 0.5, True),
    ],
)
def test_target_cleared(target_y: float, margin: float, expected: bool) -> None:
    ego = Pose(-20.0, 0.0, 0.0)
    target = Pose(0.0, target_y, math.pi / 2)
    assert target_cleared(ego, target, margin) is expected


def test_ego_cleared() -> None:
    target = Pose(0.0, -20.0, math.pi / 2)
    assert not ego_cleared(Pose(0.0, 0.0, 0.0), target)
    assert not ego_cleared(Pose(0.9 + 2.2, 0.0, 0.0), target)  # rear on the band's far edge
    assert ego_cleared(Pose(0.9 + 2.2 + 0.01, 0.0, 0.0), target)


def test_constant_speed_run_ends_with_target_cleared_when_ego_is_slower_to_arrive() -> None:
    # Shift the ego back by 3 s: the target crosses first and clears before the ego arrives.
    s = ScenarioParams(ego_speed_mps=30 * KMH, target_speed_mps=30 * KMH)
    ego0, target0 = initial_poses(s)
    shift = 3.0 * s.ego_speed_mps
    cleared_at = None
    for k in range(0, 900):
        t = k * 0.01
        ego = Pose(ego0.x_m - shift + s.ego_speed_mps * t, 0.0, 0.0)
        target = Pose(0.0, target0.y_m + s.target_speed_mps * t, math.pi / 2)
        assert not collided(ego, target)
        if target_cleared(ego, target):
            cleared_at = t
            break
    # the target's rear passes y = +0.9 when its centre is at 3.1 m: t = (41.67 + 3.1) / 8.33
    assert cleared_at == pytest.approx((-target0.y_m + 3.1) / s.target_speed_mps, abs=0.011)


# ---------------------------------------------------------------------------------------------
# Building and line of sight
# ---------------------------------------------------------------------------------------------


def test_default_building_corner_is_the_calibrated_one_clear_of_both_lanes() -> None:
    # docs/calibration.md: fitted to the paper's obstructed-field map
    assert DEFAULT_BUILDING_CORNER_X_M == pytest.approx(-3.0)
    assert DEFAULT_BUILDING_CORNER_Y_M == pytest.approx(-2.0)
    assert DEFAULT_BUILDING_CORNER_X_M < -1.75 and DEFAULT_BUILDING_CORNER_Y_M < -1.75


def test_building_quadrant_of_a_given_corner() -> None:
    building = SKETCH.obstacles[0]
    assert point_in_polygon((-7.0, -3.5), building)  # corner
    assert point_in_polygon((-50.0, -50.0), building)  # far into the quadrant
    assert not point_in_polygon((-6.9, -10.0), building)  # pavement of the target road
    assert not point_in_polygon((-10.0, -3.4), building)  # pavement of the ego road
    assert IntersectionParams(field=Field.OPEN).obstacles == ()


# these geometry tests use the corner of the paper's sketch, (-7, -3.5): 3.5 m lanes and a
# 1.75 m pavement; the calibrated default is closer to the lanes (docs/calibration.md)
SKETCH = IntersectionParams(
    field=Field.OBSTRUCTED, building_corner_x_m=-7.0, building_corner_y_m=-3.5
)
OBSTRUCTED = SKETCH


@pytest.mark.parametrize(
    ("p_from", "p_to", "visible"),
    [
        ((-30.0, -0.9), (-0.9, -27.8), False),  # deep behind the building
        ((-30.0, -0.9), (-0.9, -0.8), True),  # target already at the ego lane
        ((-6.0, -0.9), (-0.9, -60.0), True),  # ego front past the building line x = -7
        # the ray through the corner (-7, -3.5) from (-20, -0.9): y(x=-0.9) = -4.72
        ((-20.0, -0.9), (-0.9, -4.5), True),
        ((-20.0, -0.9), (-0.9, -5.0), False),
        ((-7.0, 0.0), (-7.0, -50.0), True),  # along the building face: grazing is not blocking
        ((-20.0, -3.5), (0.0, -3.5), True),  # along the other face
        ((-8.0, -3.6), (-8.0, -3.7), False),  # inside the building
    ],
)
def test_line_of_sight_table(
    p_from: tuple[float, float], p_to: tuple[float, float], visible: bool
) -> None:
    assert line_of_sight(p_from, p_to, OBSTRUCTED) is visible
    assert line_of_sight(p_to, p_from, OBSTRUCTED) is visible  # symmetric
    assert line_of_sight(p_from, p_to, IntersectionParams(field=Field.OPEN))


def test_oblique_building_face_follows_target_road() -> None:
    th = math.radians(60)
    inter = IntersectionParams(
        field=Field.OBSTRUCTED,
        crossing_angle_rad=th,
        building_corner_x_m=-7.0,
        building_corner_y_m=-3.5,
    )
    building = inter.obstacles[0]
    back = (-7.0 - 10.0 * math.cos(th), -3.5 - 10.0 * math.sin(th))  # on the oblique face
    assert point_in_polygon(back, building)
    assert not point_in_polygon((back[0] + 0.1, back[1]), building)

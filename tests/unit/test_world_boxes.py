"""Unit tests of the world of boxes (plant.world): a target from either side, the contact point
along the target's side, the synchronised target speed profile, static obstructions."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from aeb_hil.dbc.enums import RadarSensor
from aeb_hil.plant import target as tgt
from aeb_hil.plant.config import PlantConfig
from aeb_hil.plant.geometry import Pose, front_center, point_in_polygon, rectangle_corners
from aeb_hil.plant.sensors import default_radar_params, radar_visible_point
from aeb_hil.plant.world import (
    IntersectionParams,
    ScenarioParams,
    Side,
    constant_speed_poses,
    ego_cleared,
    ego_front_distances,
    initial_poses,
    target_cleared,
    target_near_normal,
    target_profile,
)

KMH = 1.0 / 3.6


def _contact_point(s: ScenarioParams, target: Pose) -> tuple[float, float]:
    """The point of the target's near side ``impact_fraction`` of its length behind its front."""
    nx, ny = target_near_normal(s)
    ahead = (0.5 - s.impact_fraction) * target.length_m
    c, si = math.cos(target.heading_rad), math.sin(target.heading_rad)
    return (
        target.x_m + 0.5 * target.width_m * nx + ahead * c,
        target.y_m + 0.5 * target.width_m * ny + ahead * si,
    )


# --- the target from the left: the course mirrored in the ego's road ---------------------------
@pytest.mark.parametrize("angle_deg", [45.0, 90.0, 120.0])
def test_target_from_the_left_is_the_mirror_image(angle_deg: float) -> None:
    right = ScenarioParams(
        ego_speed_mps=12.0, target_speed_mps=9.0, crossing_angle_rad=math.radians(angle_deg)
    )
    left = dataclasses.replace(right, target_from=Side.LEFT)
    (ego_r, tgt_r), (ego_l, tgt_l) = initial_poses(right), initial_poses(left)
    assert ego_l == ego_r
    assert tgt_l.x_m == pytest.approx(tgt_r.x_m)
    assert tgt_l.y_m == pytest.approx(-tgt_r.y_m)
    assert tgt_l.heading_rad == pytest.approx(-tgt_r.heading_rad)
    assert tgt_l.y_m > 0.0  # it comes from the ego's left
    _, target_at_impact = constant_speed_poses(left, left.lead_time_s)
    ego_at_impact, _ = constant_speed_poses(left, left.lead_time_s)
    assert front_center(ego_at_impact) == pytest.approx(_contact_point(left, target_at_impact))


def test_building_is_mirrored_with_the_target_and_stays_counter_clockwise() -> None:
    right = IntersectionParams(field="obstructed")  # type: ignore[arg-type]
    left = IntersectionParams(field="obstructed", target_from="left")  # type: ignore[arg-type]
    (poly_r,), (poly_l,) = right.obstacles, left.obstacles
    assert sorted((x, -y) for x, y in poly_r) == sorted(poly_l)
    area = 0.5 * sum(
        a[0] * b[1] - b[0] * a[1] for a, b in zip(poly_l, poly_l[1:] + poly_l[:1], strict=True)
    )
    assert area > 0.0  # counter-clockwise, as the occlusion primitive needs
    assert point_in_polygon((-10.0, 10.0), poly_l) and not point_in_polygon((-10.0, -10.0), poly_l)


@pytest.mark.parametrize("side", list(Side))
def test_clearance_follows_the_side_the_target_drives_to(side: Side) -> None:
    s = ScenarioParams(ego_speed_mps=10.0, target_speed_mps=10.0, target_from=side)
    ego, target = initial_poses(s)
    assert not target_cleared(ego, target) and not ego_cleared(ego, target)
    towards = 1.0 if side is Side.RIGHT else -1.0  # the target drives to the ego's left/right
    beyond = dataclasses.replace(target, x_m=0.0, y_m=towards * 5.0)
    assert target_cleared(ego, beyond)
    back = dataclasses.replace(target, x_m=0.0, y_m=-towards * 5.0)  # where it came from
    assert not target_cleared(ego, back)
    past = dataclasses.replace(ego, x_m=5.0)
    assert ego_cleared(past, dataclasses.replace(target, x_m=0.0, y_m=-towards * 20.0))


# --- the contact point along the target's side --------------------------------------------------
@pytest.mark.parametrize("fraction", [0.1, 0.25, 0.5, 0.9])
@pytest.mark.parametrize("side", list(Side))
def test_ego_front_meets_the_contact_point_at_the_lead_time(fraction: float, side: Side) -> None:
    s = ScenarioParams(
        ego_speed_mps=40 * KMH,
        target_speed_mps=40 * KMH,
        impact_fraction=fraction,
        target_from=side,
        target_length_m=4.023,
        target_width_m=1.712,
    )
    ego, target = constant_speed_poses(s, s.lead_time_s)
    assert front_center(ego) == pytest.approx(_contact_point(s, target), abs=1e-9)
    # at 90 deg the target's front is then fraction * L past the ego's lane centre (y = 0)
    tip = target.y_m + math.copysign(0.5 * target.length_m, math.sin(target.heading_rad))
    assert abs(tip) == pytest.approx(fraction * target.length_m)


def test_paper_default_is_the_centre_of_the_side() -> None:
    s = ScenarioParams(ego_speed_mps=10.0, target_speed_mps=10.0)
    _, target = constant_speed_poses(s, s.lead_time_s)
    assert target.y_m == pytest.approx(0.0)  # centre of side: the target centred on the ego lane


# --- the synchronised target ---------------------------------------------------------------
def test_target_profile_numbers_of_the_ncap_synchronisation() -> None:
    """80 % of v*8 s in 8 s, the last 3.5 s at v: 2.9 v over 4.5 s, from v0 = 0.2889 v."""
    v = 40 * KMH
    s = ScenarioParams(
        ego_speed_mps=v, target_speed_mps=v, target_steady_s=3.5, target_start_share=0.8
    )
    p = target_profile(s)
    assert p.ramp_s == pytest.approx(4.5)
    assert p.start_speed_mps == pytest.approx(v * (2 * 2.9 / 4.5 - 1.0))
    assert p.start_speed_mps + p.accel_mps2 * p.ramp_s == pytest.approx(v)
    assert p.travel_m(v, 8.0) == pytest.approx(0.8 * v * 8.0)
    assert p.travel_m(v, 8.0) - p.travel_m(v, 4.5) == pytest.approx(3.5 * v)  # steady at v


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"target_steady_s": 8.0}, "target_steady_s"),
        ({"target_steady_s": -0.1}, "target_steady_s"),
        ({"target_steady_s": 3.5, "target_start_share": 0.3}, "target_start_share"),
        ({"target_start_share": 0.8}, "target_start_share"),  # without a steady phase
        ({"impact_fraction": 0.0}, "impact_fraction"),
        ({"impact_fraction": 1.0}, "impact_fraction"),
        ({"lane_width_m": 1.5}, "lane_width_m"),
        ({"lane_width_m": math.nan}, "lane_width_m"),
        ({"target_from": "above"}, "target_from"),
        ({"obstructions": (Pose(-30.0, 0.0, 0.0, 4.0, 1.8),)}, "ego's swept path"),
        ({"obstructions": (Pose(0.0, -30.0, 0.0, 4.0, 1.8),)}, "target's swept path"),
        ({"obstructions": ((1.0, 2.0),)}, "obstructions"),
    ],
)
def test_bad_world_parameters_are_named(changes: dict[str, object], message: str) -> None:
    base: dict[str, object] = {"ego_speed_mps": 10.0, "target_speed_mps": 10.0}
    with pytest.raises(ValueError, match=message):
        ScenarioParams(**{**base, **changes})  # type: ignore[arg-type]


@pytest.mark.parametrize("share", [0.75, 0.8, 1.0, 1.2])
def test_stepped_target_reaches_the_impact_point_with_the_ego(share: float) -> None:
    """The plant's target model, stepped at 1 kHz, arrives where the world put the impact."""
    v = 30 * KMH
    s = ScenarioParams(
        ego_speed_mps=v, target_speed_mps=v, target_steady_s=3.5, target_start_share=share
    )
    _, start = initial_poses(s)
    state = tgt.initial_state(start, "collision", v, s)
    for _ in range(round(s.lead_time_s * 1000)):
        state = tgt.step(state, 0.001)
    _, expected = constant_speed_poses(s, s.lead_time_s)
    assert (state.x_m, state.y_m) == pytest.approx((expected.x_m, expected.y_m), abs=1e-6)
    assert state.speed_mps == pytest.approx(v)


def test_stops_variant_still_brakes_to_a_standstill() -> None:
    s = ScenarioParams(ego_speed_mps=10.0, target_speed_mps=10.0)
    _, start = initial_poses(s)
    state = tgt.initial_state(start, "stops", 10.0, s)
    assert state.accel_mps2 < 0.0
    for _ in range(20000):
        state = tgt.step(state, 0.001)
    assert state.speed_mps == 0.0 and state.vx_mps == 0.0 and state.vy_mps == 0.0


def test_nuisance_variant_with_a_speed_profile_is_refused() -> None:
    with pytest.raises(ValueError, match="target_steady_s"):
        PlantConfig(variant="ahead", target_steady_s=3.5, target_start_share=0.8)


# --- static boxes ---------------------------------------------------------------------------
PARKED = Pose(-25.0, -3.0, 0.0, 4.4, 1.8)


def test_boxes_are_obstacles_for_occlusion_and_given_counter_clockwise() -> None:
    s = ScenarioParams(ego_speed_mps=10.0, target_speed_mps=10.0, obstructions=(PARKED,))
    assert s.intersection.obstacles == (rectangle_corners(PARKED),)
    with_building = dataclasses.replace(s, field="obstructed")  # type: ignore[arg-type]
    assert len(with_building.intersection.obstacles) == 2


def test_a_parked_car_hides_the_target_from_the_right_radar() -> None:
    """The same box that the plan draws blocks the radar's line of sight."""
    ego = Pose(-30.0, 0.0, 0.0, 4.4, 1.8)
    target = Pose(-20.0, -12.0, 0.5 * math.pi, 4.4, 1.8)
    right = default_radar_params(RadarSensor.RIGHT)
    free = IntersectionParams()
    blocked = IntersectionParams(obstructions=(Pose(-24.0, -5.0, 0.0, 8.0, 2.0),))
    assert radar_visible_point(right, ego, target, free) is not None
    assert radar_visible_point(right, ego, target, blocked) is None


def test_plant_config_carries_boxes_as_json_lists() -> None:
    config = PlantConfig(obstructions=[[-25.0, -3.0, 0.0, 4.4, 1.8]])  # type: ignore[arg-type]
    again = PlantConfig.from_json(__import__("json").dumps(config.to_dict()))
    assert again.world().obstructions == (PARKED,)
    assert again.world().intersection.obstacles == (rectangle_corners(PARKED),)


# --- property: the mirror ------------------------------------------------------------------
@given(
    ego_kph=st.floats(10.0, 120.0),
    target_kph=st.floats(10.0, 120.0),
    angle_deg=st.floats(45.0, 135.0),
    fraction=st.floats(0.05, 0.95),
)
def test_distances_to_the_target_path_do_not_depend_on_the_side(
    ego_kph: float, target_kph: float, angle_deg: float, fraction: float
) -> None:
    right = ScenarioParams(
        ego_speed_mps=ego_kph * KMH,
        target_speed_mps=target_kph * KMH,
        crossing_angle_rad=math.radians(angle_deg),
        impact_fraction=fraction,
    )
    left = dataclasses.replace(right, target_from=Side.LEFT)
    ego, _ = initial_poses(right)
    assert ego_front_distances(ego, left) == ego_front_distances(ego, right)

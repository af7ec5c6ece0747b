"""Crossing-point TTC (eq. 5.7-5.11)."""

from __future__ import annotations

import math

import pytest

from aeb_hil.ecu_emulator.logic.ttc import (
    Track,
    TtcParams,
    conflict_delta_s,
    crossing_point,
    delta_s,
    ego_front_track,
    extrapolate_global,
    radar_ttc,
    ttc_between,
    ttc_from_ttr,
    velocity_in_frame,
)

KMH = 1.0 / 3.6
P = TtcParams()
CONST_HALF = TtcParams(
    delta_speed_points_mps=(0.0,),
    delta_values_s=(0.5,),
    delta_target_extent_m=0.0,
    delta_ego_extent_m=0.0,
)


def test_crossing_point_of_orthogonal_paths() -> None:
    c = crossing_point(Track(0.0, 0.0, 10.0, 0.0), Track(20.0, -10.0, 0.0, 5.0))
    assert c is not None
    assert (c.x_m, c.y_m, c.ttr_a_s, c.ttr_b_s) == pytest.approx((20.0, 0.0, 2.0, 2.0))


def test_crossing_point_of_axis_aligned_paths_where_tan_is_undefined() -> None:
    # Ego heading +y (tan θ infinite in eq. 5.7), target heading +x.
    c = crossing_point(Track(0.0, -20.0, 0.0, 10.0), Track(-10.0, 0.0, 10.0, 0.0))
    assert c is not None
    assert (c.x_m, c.y_m, c.ttr_a_s, c.ttr_b_s) == pytest.approx((0.0, 0.0, 2.0, 1.0))


def test_crossing_point_matches_eq_5_7_5_8_for_generic_headings() -> None:
    xe, ye, te = 1.0, 2.0, math.radians(20.0)
    xt, yt, tt = 30.0, -15.0, math.radians(110.0)
    c = crossing_point(
        Track(xe, ye, 8.0 * math.cos(te), 8.0 * math.sin(te)),
        Track(xt, yt, 6.0 * math.cos(tt), 6.0 * math.sin(tt)),
    )
    assert c is not None
    # eq. 5.7 and eq. 5.8 as printed in the paper
    x_plus = ((ye - yt) - (xe * math.tan(te) - xt * math.tan(tt))) / (math.tan(tt) - math.tan(te))
    cot_e, cot_t = 1.0 / math.tan(te), 1.0 / math.tan(tt)
    y_plus = ((xe - xt) - (ye * cot_e - yt * cot_t)) / (cot_t - cot_e)
    assert c.x_m == pytest.approx(x_plus)
    assert c.y_m == pytest.approx(y_plus)
    # eq. 5.9-5.10: TTR = distance / speed
    assert c.ttr_a_s == pytest.approx(math.hypot(x_plus - xe, y_plus - ye) / 8.0)
    assert c.ttr_b_s == pytest.approx(math.hypot(x_plus - xt, y_plus - yt) / 6.0)


@pytest.mark.parametrize(
    ("a", "b"),
    [
        (Track(0, 0, 10, 0), Track(0, 5, 7, 0)),  # parallel
        (Track(0, 0, 10, 0), Track(50, 5, -7, 0)),  # antiparallel
        (Track(0, 0, 10, 0), Track(20, -5, 0, 0)),  # standing target
        (Track(0, 0, 0, 0), Track(20, -5, 0, 5)),  # standing ego
        (Track(0, 0, 10, 0), Track(20, -5, 10, 1e-8)),  # parallel within tolerance
        (Track(0, 0, math.nan, 0), Track(20, -5, 0, 5)),
    ],
)
def test_no_crossing_point(a: Track, b: Track) -> None:
    assert crossing_point(a, b) is None


@pytest.mark.parametrize(
    ("ttr_t", "ttr_e", "delta", "expected"),
    [
        (2.0, 2.5, 0.5, 2.0),  # |ΔTTR| = δ exactly: inclusive
        (2.5, 2.0, 0.5, 2.0),
        (2.0, 2.5 + 2.0**-20, 0.5, None),  # just beyond δ
        (3.0, 1.0, 0.5, None),
        (1.2, 1.2, 0.0, 1.2),
    ],
)
def test_eq_5_11_delta_edge(
    ttr_t: float, ttr_e: float, delta: float, expected: float | None
) -> None:
    assert ttc_from_ttr(ttr_t, ttr_e, delta) == expected


@pytest.mark.parametrize(
    ("y0", "expected"),
    [
        (10.0, 2.0),  # target TTR 2.5, ego TTR 2.0: |Δ| = δ = 0.5 → TTC = 2.0
        (10.0 + 1e-6, None),  # just beyond δ
        (6.0, 1.5),  # target first
        (8.0, 2.0),  # equal TTRs
    ],
)
def test_ttc_between_delta_edge_geometry(y0: float, expected: float | None) -> None:
    res = ttc_between(Track(0.0, 0.0, 10.0, 0.0), Track(20.0, -y0, 0.0, 4.0), CONST_HALF)
    if expected is None:
        assert res is None
    else:
        assert res is not None
        assert res.ttc_s == pytest.approx(expected, abs=1e-12)
        assert res.ego_distance_m == pytest.approx(20.0)


@pytest.mark.parametrize(
    "target",
    [
        Track(-20.0, -8.0, 0.0, 4.0),  # crossing point behind the ego
        Track(20.0, 8.0, 0.0, 4.0),  # target already past the ego path (point behind it)
    ],
)
def test_point_behind_a_vehicle_is_no_conflict(target: Track) -> None:
    assert ttc_between(Track(0.0, 0.0, 10.0, 0.0), target, TtcParams()) is None


@pytest.mark.parametrize(
    ("v_kmh", "expected"),
    [
        (-5.0, 1.0),
        (0.0, 1.0),
        (20.0, 1.0),
        (30.0, 0.875),
        (40.0, 0.75),
        (50.0, 0.65),
        (60.0, 0.55),
        (90.0, 0.55),
    ],
)
def test_delta_table_interpolation(v_kmh: float, expected: float) -> None:
    # a non-flat table (the pre-calibration geometric estimate) exercises the interpolation
    table = TtcParams(delta_values_s=(1.0, 1.0, 0.75, 0.55))
    assert delta_s(v_kmh * KMH, table) == pytest.approx(expected)


def _delta(ego_kmh: float, target_kmh: float) -> float:
    return conflict_delta_s(ego_kmh * KMH, target_kmh * KMH, P)


@pytest.mark.parametrize("ego_kmh", [5.0, 20.0, 37.0, 60.0])
def test_calibrated_delta_covers_the_slowest_paper_target(ego_kmh: float) -> None:
    """δ exceeds the 1.57 s ΔTTR of a 5 km/h target on the paper's collision course ((L/2)/v_t
    with the radar on the target's front corner) plus 0.1 s of radar noise, at every ego speed."""
    assert _delta(ego_kmh, 5.0) > 2.175 / (5.0 * KMH) + 0.1


@pytest.mark.parametrize(
    ("ego_kmh", "target_kmh"), [(20, 20), (20, 60), (40, 40), (60, 20), (60, 60)]
)
def test_calibrated_delta_excludes_targets_crossing_1_5_s_apart(
    ego_kmh: float, target_kmh: float
) -> None:
    """Nuisance: a target clearing the zone 1.5 s (post-encroachment time) ahead or behind has
    |ΔTTR| of at least 1.5 s; δ stays below that at the nuisance grid's speeds."""
    assert _delta(ego_kmh, target_kmh) < 1.5


def test_radar_ttc_60_60_collision_course() -> None:
    v = 60 * KMH
    res = radar_ttc(25.0, -25.0, -v, v, v, P)  # target from the right, 25 m ahead / right
    assert res is not None
    assert res.ttc_s == pytest.approx(1.5)
    assert res.ttr_ego_s == pytest.approx(1.5)
    assert (res.crossing_x_m, res.crossing_y_m) == pytest.approx((25.0, 0.0))


def test_radar_and_v2v_agree_on_the_same_scene() -> None:
    v_e, v_t, length = 50 * KMH, 30 * KMH, 4.4
    # Global: ego centre at (-32.2, 0) heading +x, front at -30; target centre (0, -20) heading +y.
    ego = ego_front_track(-30.0 - length / 2, 0.0, v_e, 0.0, length)
    assert ego.x_m == pytest.approx(-30.0)
    tgt = extrapolate_global(0.0, -20.0, v_t, math.pi / 2, 0.0)
    v2v = ttc_between(ego, tgt, P)
    radar = radar_ttc(30.0, -20.0, -v_e, v_t, v_e, P)
    assert v2v is not None and radar is not None
    assert v2v.ttc_s == pytest.approx(radar.ttc_s)
    assert v2v.ego_distance_m == pytest.approx(radar.ego_distance_m)


def test_extrapolation_by_message_age() -> None:
    t = extrapolate_global(1.0, 2.0, 10.0, math.pi / 2, 0.1)
    assert (t.x_m, t.y_m, t.vx_mps, t.vy_mps) == pytest.approx((1.0, 3.0, 0.0, 10.0))
    f = ego_front_track(0.0, 0.0, 10.0, math.pi, 4.0, 0.2)
    assert (f.x_m, f.y_m) == pytest.approx((-4.0, 0.0))


def test_velocity_in_ego_frame() -> None:
    # Target heading north, ego heading east: target moves to the ego's left (+y).
    assert velocity_in_frame(5.0, math.pi / 2, 0.0) == pytest.approx((0.0, 5.0))
    assert velocity_in_frame(5.0, 0.0, math.pi / 2) == pytest.approx((0.0, -5.0))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"delta_speed_points_mps": (0.0, 1.0), "delta_values_s": (1.0,)}, "delta_values_s"),
        ({"delta_speed_points_mps": (1.0, 0.0), "delta_values_s": (1.0, 1.0)}, "delta_speed"),
        ({"delta_values_s": (1.0, -1.0, 1.0, 1.0)}, "delta_values_s"),
        ({"min_speed_mps": 0.0}, "min_speed_mps"),
        ({"parallel_sin_tol": 1.0}, "parallel_sin_tol"),
    ],
)
def test_params_validation(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        TtcParams(**kwargs)  # type: ignore[arg-type]
